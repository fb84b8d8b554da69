"""proposed_road through the daemon's measurement path where the estimate is poor.

Off every suite, found by a Monte Carlo sweep of bumps and potholes (README, "Off the suite"):
through the sensor path the estimated body velocity is wrong by about its own size where the
body hardly moves, and wrong in phase where the estimator's model has the nominal mass and the
car is lighter. The command filter's derivative of that estimate (``velocity_error_rate =
"filter"``, as the paper) put its error, largest at 5-10 Hz, into the command with a gain that
grows with frequency; the design model's rate (``model``, the default) does not. Measured
(Wk change against passive on the true states; sensor path, 500 Hz):

    road                                              filter      model
    physical corner, flat road, 0.1 mm height noise   +60.9 %     +1.1 %
    paper plant, 404 kg, 1 cm x 1.67 m at 20.2 m/s    +33.0 %     +6.6 %
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference
from pneusus_hil.sim.scenario import Scenario, scenario_from_mapping

RATE_HZ = 500.0
WK = "rms_acceleration_iso_wk_m_s2"

FLAT_PHYSICAL: dict[str, Any] = {
    "base": "iso8608-c", "duration_s": 6.0, "plant": {"model": "physical"},
    "road": {"kind": "flat"}, "mass": {"kind": "constant", "value_kg": 550.0},
}
LIGHT_CAR_BUMP: dict[str, Any] = {
    "base": "bump", "duration_s": 4.0,
    "road": {"kind": "bump", "amplitude_m": 0.01, "length_m": 1.67, "speed_m_s": 20.2,
             "start_time_s": 1.0},
    "mass": {"kind": "constant", "value_kg": 404.0},
    "initial_state": {"body_height_m": 0.0, "body_velocity_m_s": 0.0, "wheel_height_m": 0.0,
                      "wheel_velocity_m_s": 0.0, "bellow_pressure_pa": 0.0},
}


def _wk_ratio(scenario: Scenario) -> float:
    """proposed_road's Wk through the sensor path over passive's on the true states."""
    passive = run_closed_loop(
        scenario, make_controller("passive", scenario.controller, RATE_HZ), RATE_HZ)
    road = run_hil_reference(scenario, "proposed_road", RATE_HZ, Codec.from_dbc())
    settings = kpi_settings_for(scenario)
    assert road.divergence_time_s is None
    return (compute_kpis(road.series, settings)[WK]
            / compute_kpis(passive.series, settings)[WK])


@pytest.mark.slow
@pytest.mark.parametrize(("table", "limit"), [(FLAT_PHYSICAL, 1.10), (LIGHT_CAR_BUMP, 1.15)],
                         ids=["flat-physical-0.1mm-noise", "light-car-small-bump"])
def test_the_estimates_error_does_not_make_the_ride_worse_than_passive(
        table: dict[str, Any], limit: float) -> None:
    assert _wk_ratio(scenario_from_mapping(table, None, "estimate-error")) <= limit


@pytest.mark.slow
def test_the_filters_derivative_of_the_estimate_was_what_cost_it() -> None:
    """The same flat road with ``velocity_error_rate = "filter"``: +61 % against passive (the
    comparison above is not one the model rate passes by luck of the road)."""
    scenario = scenario_from_mapping(FLAT_PHYSICAL, None, "estimate-error")
    road = dataclasses.replace(scenario.controller.proposed_road, velocity_error_rate="filter")
    filtered = dataclasses.replace(
        scenario, controller=dataclasses.replace(scenario.controller, proposed_road=road))
    assert _wk_ratio(filtered) > 1.4
