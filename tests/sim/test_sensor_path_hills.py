"""A 30 cm change of road level stays inside the height sensors' range (README, "Off the suite
and through the daemon", hills; "Open problems", the height sensors): the sensor path estimates
the velocities as on any road and rides like full state. With the range declared 0.2 m the
heights saturated there and the body-velocity error was 71 % (proposed_road +89 % against
passive through the sensor path, full state -5 %)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.suite.definition import load_suite

REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
RATE_HZ = 200.0
WK = "rms_acceleration_iso_wk_m_s2"


@pytest.mark.slow
def test_a_30_cm_hill_is_measured_and_ridden_like_full_state() -> None:
    suite = load_suite(REPOSITORY_ROOT / "scenarios" / "suite-hills.toml")
    case = next(case for case in suite.cases if case.name == "hill-down-30cm-40m-20ms")
    scenario = case.scenario()
    codec = Codec.from_dbc()
    sensor = run_hil_reference(scenario, "proposed_road", RATE_HZ, codec, duration_s=5.0)
    full = run_closed_loop(scenario, make_controller("proposed_road", scenario.controller,
                                                     RATE_HZ), RATE_HZ, duration_s=5.0)
    assert sensor.divergence_time_s is None
    assert min(sensor.series["wheel_height_m"]) < -0.29  # the road went below the old range
    errors = velocity_estimation_errors(sensor.series)
    assert errors["body_velocity_estimation_error"] < 0.05
    settings = kpi_settings_for(scenario)
    ratio = compute_kpis(sensor.series, settings)[WK] / compute_kpis(full.series, settings)[WK]
    assert ratio == pytest.approx(1.0, abs=0.05)
