"""Road acceptance in simulated time: the funnel re-plans instead of breaking, and
``proposed_road`` beats passive where the valve has the authority (full state, 500 Hz).

The comfort thresholds are the issue's acceptance criteria (Wk RMS against passive): at least
25 % lower on ISO 8608 class B at 20 m/s, 15 % on class C at 20 m/s, 75 % on a 5 cm x 5 m
cosine bump at 10 m/s. One seed each here; the evaluation over the whole road suite is in the
report of the change.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant_emulator.profiles import ConstantMass
from plant_emulator.road import BumpRoad
from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.funnel import FunnelSettings
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import Scenario, bump_scenario, iso8608_scenario

RATE_HZ = 500.0


def _kpis(scenario: Scenario, name: str) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    run = run_closed_loop(scenario, make_controller(name, scenario.controller, RATE_HZ), RATE_HZ)
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s), run.series


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ppf", "proposed"])
def test_the_paper_funnel_breaks_on_the_bump_where_the_replanning_funnel_does_not(
    name: str,
) -> None:
    scenario = bump_scenario()
    paper = dataclasses.replace(
        scenario,
        controller=dataclasses.replace(scenario.controller, funnel=FunnelSettings(mode="paper")),
    )
    broken, _ = _kpis(paper, name)
    assert not np.isnan(broken["divergence_time_s"])  # the paper's funnel: 2.1-2.2 s
    kpis, series = _kpis(scenario, name)
    assert np.isnan(kpis["divergence_time_s"])
    assert kpis["funnel_replans"] > 0 and kpis["ppf_violation_samples"] == 0
    assert all(np.all(np.isfinite(values)) for values in series.values())


def _bump(height_m: float, length_m: float, speed_m_s: float) -> Scenario:
    return Scenario(
        name="bump", road=BumpRoad(height_m, length_m, speed_m_s, 1.0), mass=ConstantMass(550.0),
        initial_state=(0.0, 0.0, 0.0, 0.0, 0.5e5), duration_s=5.0,
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "reduction"),
    [
        (iso8608_scenario("B", 20.0, 1), 0.25),
        (iso8608_scenario("C", 20.0, 1), 0.15),
        (_bump(0.05, 5.0, 10.0), 0.75),
    ],
    ids=["iso-B-20mps", "iso-C-20mps", "bump-5cm-5m-10mps"],
)
def test_proposed_road_meets_the_comfort_targets(scenario: Scenario, reduction: float) -> None:
    road, series = _kpis(scenario, "proposed_road")
    passive, _ = _kpis(scenario, "passive")
    key = "rms_acceleration_iso_wk_m_s2"
    assert road[key] <= (1.0 - reduction) * passive[key]
    assert np.isnan(road["divergence_time_s"]) and road["ppf_violation_samples"] == 0
    assert road["max_abs_rsd_after_skip"] < max(1.0, passive["max_abs_rsd_after_skip"])
    assert np.max(np.abs(series["valve_voltage_v"])) <= scenario.controller.saturation_bound_v
