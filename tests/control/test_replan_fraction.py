"""proposed_road's funnel re-plans at ``replan_fraction`` (0.8) of its bound, not at the shared
0.97 (:mod:`pneusus_hil.control.proposed_road`, item 11)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.proposed_road import road_ready_parameters
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import scenario_from_mapping
from pneusus_hil.suite.definition import load_suite

RATE_HZ = 500.0


def test_the_fraction_is_proposed_roads_own_and_validated() -> None:
    parameters = ControllerParameters()
    assert parameters.funnel.trigger_fraction == 0.97  # every other funnel controller's
    road = road_ready_parameters(parameters)
    assert road.funnel.trigger_fraction == road.funnel.restart_fraction == 0.8
    configured = road_ready_parameters(ControllerParameters.from_table(
        {"proposed_road": {"replan_fraction": 0.9}, "funnel": {"trigger_fraction": 0.5,
                                                                "restart_fraction": 0.5}}))
    assert configured.funnel.trigger_fraction == configured.funnel.restart_fraction == 0.9
    with pytest.raises(ConfigError, match="replan_fraction"):
        ControllerParameters.from_table({"proposed_road": {"replan_fraction": 1.2}})


def _long_wave_wk(controller: str, replan_fraction: float = 0.8) -> float:
    scenario = scenario_from_mapping({
        "road": {"kind": "sine", "amplitude_m": 0.10, "frequency_hz": 0.2},
        "mass": {"kind": "constant", "value_kg": 550.0},
        "initial_state": {"body_height_m": 0.0, "body_velocity_m_s": 0.0,
                          "wheel_height_m": 0.0, "wheel_velocity_m_s": 0.0,
                          "bellow_pressure_pa": 0.0},
        "duration_s": 10.0,
    }, None, "long-wave")
    road = dataclasses.replace(scenario.controller.proposed_road, replan_fraction=replan_fraction)
    parameters = dataclasses.replace(scenario.controller, proposed_road=road)
    result = run_closed_loop(scenario, make_controller(controller, parameters, RATE_HZ), RATE_HZ)
    assert result.divergence_time_s is None
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    return kpis["rms_acceleration_iso_wk_m_s2"]


def test_a_long_road_wave_rides_better_than_passive() -> None:
    """A 0.2 Hz sine of 10 cm, paper plant, full state, 500 Hz (off every suite): with the
    shared 0.97 the body rode at the funnel edge and the law asked for +-10 V bursts, +24 %
    Wk against passive (measured); at 0.8 -26 %."""
    passive = _long_wave_wk("passive")
    assert _long_wave_wk("proposed_road") < 0.85 * passive
    assert _long_wave_wk("proposed_road", replan_fraction=0.97) > passive


@pytest.mark.slow
@pytest.mark.parametrize("file_name", ["suite-long-waves.toml", "suite-long-waves-physical.toml"])
def test_the_shipped_long_waves_ride_better_with_the_lower_fraction(file_name: str) -> None:
    """The seven long waves and ramps on each plant (full state, 500 Hz): proposed_road better
    than passive on at least six, and its mean Wk change at least 10 points below that with the
    shared 0.97 (measured: paper plant -38.3 against -23.2 %, physical -38.0 against -22.0 %)."""
    path = Path(__file__).resolve().parents[2] / "scenarios" / file_name
    changes: dict[float, list[float]] = {0.8: [], 0.97: []}
    for case in load_suite(path).cases:
        scenario = case.scenario()
        passive = run_closed_loop(scenario, make_controller("passive", scenario.controller,
                                                            RATE_HZ), RATE_HZ)
        passive_wk = compute_kpis(passive.series, kpi_settings_for(scenario),
                                  None)["rms_acceleration_iso_wk_m_s2"]
        for fraction in changes:
            road = dataclasses.replace(scenario.controller.proposed_road, replan_fraction=fraction)
            parameters = dataclasses.replace(scenario.controller, proposed_road=road)
            result = run_closed_loop(
                scenario, make_controller("proposed_road", parameters, RATE_HZ), RATE_HZ)
            assert result.divergence_time_s is None, case.name
            wk = compute_kpis(result.series, kpi_settings_for(scenario),
                              None)["rms_acceleration_iso_wk_m_s2"]
            changes[fraction].append(wk / passive_wk - 1.0)
    assert len(changes[0.8]) == 7
    assert sum(change < 0.0 for change in changes[0.8]) >= 6
    mean = {fraction: sum(values) / len(values) for fraction, values in changes.items()}
    assert mean[0.8] < mean[0.97] - 0.10
