"""proposed_road's optional rebound guard: no filling while extended beyond rebound_guard_m and
still extending (``[controller.proposed_road] rebound_guard_m``, 0 = off, the default)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.suite.definition import load_suite

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PHYSICAL_SUITE = SCENARIOS / "suite-robustness-physical.toml"


def _last_command(guard_m: float, body_velocity_m_s: float, wheel_velocity_m_s: float) -> float:
    """The command after five periods with the body 3 cm above the wheel (3.5 cm at the end)."""
    parameters = ControllerParameters.from_table({"proposed_road": {"rebound_guard_m": guard_m}})
    controller = make_controller("proposed_road", parameters, 500.0)
    controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
    for k in range(1, 6):
        wheel_m = -0.001 * k if wheel_velocity_m_s < 0.0 else 0.0
        output = controller.step(k * 0.002, Measurement(
            0.03, body_velocity_m_s, wheel_m, wheel_velocity_m_s, 0.0, 550.0))
    return output.valve_voltage_v


def test_the_guard_stops_filling_only_while_extended_and_extending() -> None:
    # The wheel falls away under a still body: the law fills to hold the body up.
    assert _last_command(0.0, 0.0, -0.5) == 10.0
    assert _last_command(0.02, 0.0, -0.5) == 0.0
    assert _last_command(0.05, 0.0, -0.5) == 10.0  # not extended that far
    # Extended but compressing (the body falls towards the wheel): not the guard's case.
    assert _last_command(0.02, -0.5, 0.0) == _last_command(0.0, -0.5, 0.0) == 10.0


def test_the_guard_is_off_by_default_and_validated() -> None:
    assert ControllerParameters().proposed_road.rebound_guard_m == 0.0
    with pytest.raises(ConfigError, match="rebound_guard_m"):
        ControllerParameters.from_table({"proposed_road": {"rebound_guard_m": -0.01}})


@pytest.mark.slow
def test_the_guard_softens_the_physical_table_top_hump() -> None:
    """The 7 cm table-top hump at 8 m/s on the physical corner (full state, 500 Hz): without
    the guard the law holds the body up as the wheel drops off the plateau and hits the rebound
    stop (+29.9 % Wk against passive measured with the shared 0.97 re-plan fraction, +54.6 %
    with proposed_road's 0.8); with 2 cm +17.6 % and +34.1 %. Measured, as then, without the
    feed-forward guard (which takes the hump below passive by itself, its own test) and without
    the auxiliary system for the valve's bound (a later round's)."""
    case = next(c for c in load_suite(PHYSICAL_SUITE).cases
                if c.name == "table-hump-7cm-4m-8ms")
    scenario = case.scenario()
    wk = {}
    for guard_m in (0.0, 0.02):
        road = dataclasses.replace(scenario.controller.proposed_road, rebound_guard_m=guard_m,
                                   feed_forward_guard_rho_inf=0.0,
                                   saturation_compensation="off")
        parameters = dataclasses.replace(scenario.controller, proposed_road=road)
        result = run_closed_loop(scenario, make_controller("proposed_road", parameters, 500.0),
                                 500.0)
        kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
        assert result.divergence_time_s is None
        wk[guard_m] = kpis["rms_acceleration_iso_wk_m_s2"]
    assert wk[0.0] == pytest.approx(0.9984, rel=1e-3)  # the run measured for the README
    assert wk[0.02] < 0.95 * wk[0.0]
