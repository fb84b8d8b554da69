"""The bump stops in the daemon's estimation: one force law, the model-based filter told it as a
known force, the daemon's ``[estimator]`` taking the corner's stops from ``[static_pressure]``,
and what it buys through the sensor path on the physical corner.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from plant_emulator.ops import SCALAR_OPS
from plant_emulator.physical_corner import PhysicalCorner
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import FlatRoad
from pneusus_hil.can.codec import Codec
from pneusus_hil.daemon.config import daemon_config_from_mapping
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.bump_stops import BUMP_STOP_FIELDS, bump_stop_force_n
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.sim.scenario import (
    daemon_estimation_settings,
    daemon_height_noise_tables,
    daemon_static_pressure_table,
    paper_scenario,
    scenario_from_mapping,
)

REST = {"body_height_m": 0.0, "body_velocity_m_s": 0.0, "wheel_height_m": 0.0,
        "wheel_velocity_m_s": 0.0, "bellow_pressure_pa": 0.0}


def _physical(road: dict, duration_s: float = 2.0):
    return scenario_from_mapping({
        "base": "bump", "duration_s": duration_s, "plant": {"model": "physical"}, "road": road,
        "mass": {"kind": "constant", "value_kg": 550.0}, "initial_state": REST,
    }, None, "test")


# --- the force law -------------------------------------------------------------------------


def test_the_stop_force_is_zero_in_the_free_travel_and_k_e_plus_k3_e3_beyond() -> None:
    k, k3 = 50_000.0, 2e9
    for deflection_m in (-0.04, -0.02, 0.0, 0.01, 0.03):
        assert bump_stop_force_n(deflection_m, 0.04, 0.03, k, k3) == 0.0
    # 1 cm into the jounce stop pushes the body up, 1 cm beyond the rebound stop pulls it down
    assert bump_stop_force_n(-0.05, 0.04, 0.03, k, k3) == pytest.approx(k * 0.01 + k3 * 1e-6)
    assert bump_stop_force_n(0.04, 0.04, 0.03, k, k3) == pytest.approx(-(k * 0.01 + k3 * 1e-6))


def test_the_law_is_the_plant_emulators_physical_corner() -> None:
    """The estimation's stop force against the emulator's own model of the corner (written
    separately, against its ops): its suspension force minus bellow, spring and damper, at rest
    (velocities 0) over deflections inside and beyond both stops, with the corner's data as
    ``[static_pressure]`` and so the daemon's ``[estimator]`` get it."""
    corner = PhysicalParameters()
    car = PhysicalCorner(corner, FlatRoad(), ConstantMass(550.0))
    stops = StaticPressureSettings(mode="estimated").bump_stops()
    assert stops == {name: getattr(corner, name) for name in BUMP_STOP_FIELDS}
    settings = ModelBasedEstimatorSettings(**stops)
    for deflection_m in np.linspace(-0.07, 0.07, 29):
        state = car.initial_state((float(deflection_m), 0.0, 0.0, 0.0, 0.0))
        suspension_n, _, bellow_n, *_ = car._forces(SCALAR_OPS, state, 0.0, 0.0)
        plant_stop_n = (suspension_n - bellow_n - corner.spring_force_at_ride_height_n
                        + corner.suspension_stiffness_n_m * float(deflection_m))
        assert settings.bump_stop_force_n(float(deflection_m)) == pytest.approx(
            plant_stop_n, rel=1e-9, abs=1e-6)


# --- settings ------------------------------------------------------------------------------


def test_by_default_the_model_has_no_stops_as_the_paper_corner() -> None:
    assert not ModelBasedEstimatorSettings().has_bump_stops
    assert StaticPressureSettings().bump_stops() == {}
    assert daemon_estimation_settings(paper_scenario()) == (None, None)
    assert not daemon_config_from_mapping({}).estimator.has_bump_stops


def test_a_physical_corners_daemon_takes_the_stops_from_its_static_pressure_table() -> None:
    """The offline sensor path and a daemon configured with the corner's tables run the same
    filter (what the lock-step HIL test relies on)."""
    scenario = _physical({"kind": "flat"})
    offline, _ = daemon_estimation_settings(scenario)
    assert offline is not None and offline.has_bump_stops
    text = daemon_static_pressure_table(scenario) + "\n" + daemon_height_noise_tables(scenario)
    assert daemon_config_from_mapping(tomllib.loads(text)).estimator == offline


def test_stops_named_in_the_estimator_table_win_over_the_static_pressure_ones() -> None:
    config = daemon_config_from_mapping({
        "static_pressure": {"mode": "estimated"},
        "estimator": {"bump_stop_stiffness_n_m": 0.0},
    })
    assert not config.estimator.has_bump_stops  # a corner told to model none has none
    config = daemon_config_from_mapping({"estimator": {"bump_stop_stiffness_n_m": 30_000.0,
                                                       "rebound_stop_gap_m": 0.05}})
    assert config.estimator.bump_stop_stiffness_n_m == 30_000.0
    assert config.estimator.rebound_stop_gap_m == 0.05


@pytest.mark.parametrize("field", BUMP_STOP_FIELDS)
def test_a_negative_stop_field_is_a_config_error_naming_it(field: str) -> None:
    with pytest.raises(ConfigError, match=f"estimator.{field}"):
        daemon_config_from_mapping({"estimator": {field: -1.0}}, source="ecu.toml")


# --- what it buys ----------------------------------------------------------------------------


@pytest.mark.slow  # four closed-loop runs of 2 s through the sensor path
@pytest.mark.parametrize("height_m", [0.12, -0.10], ids=["12cm-bump", "10cm-pothole"])
def test_knowing_the_stops_keeps_the_body_velocity_estimate_through_a_stop_contact(
        height_m: float) -> None:
    """Physical corner, 3 m long bump / pothole at 8 m/s, passive: the suspension meets its
    stops (max |RSD| 1.37-1.46). Measured (body-velocity error RMS / RMS true velocity after
    0.5 s): 1.4 % with the stops against 17.6 % without (bump), 1.0 % against 20.4 %
    (pothole)."""
    scenario = _physical({"kind": "bump", "amplitude_m": height_m, "length_m": 3.0,
                          "speed_m_s": 8.0, "start_time_s": 0.6})
    estimator, validator = daemon_estimation_settings(scenario)
    assert estimator is not None
    without = dataclasses.replace(estimator, bump_stop_stiffness_n_m=0.0,
                                  bump_stop_cubic_stiffness_n_m3=0.0)
    errors = {}
    for name, settings in (("stops", estimator), ("none", without)):
        run = run_hil_reference(scenario, "passive", 500.0, Codec.from_dbc(),
                                estimator=settings, validator=validator)
        assert float(np.max(np.abs(run.series["relative_suspension_deflection"]))) > 1.2
        errors[name] = velocity_estimation_errors(run.series)["body_velocity_estimation_error"]
    assert errors["stops"] < 0.03
    assert errors["none"] > 5.0 * errors["stops"]
