"""The static-pressure reference (pneusus_hil.estimation.static_pressure) in simulated time:
``zero`` passes the reading on, ``estimated`` finds the static pressure of an unknown load on the
physical corner, follows load steps, survives roads and the stops, and leaves a repeated sample
exactly where it was (the lock-step pre-roll)."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from plant_emulator.physical import PhysicalQuarterCar
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.profiles import ConstantMass, StepMass
from plant_emulator.road import FlatRoad
from plant_emulator.stepper import PlantStepper
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.static_pressure import (
    StaticPressureEstimator,
    StaticPressureSettings,
)
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.measurement import EstimatedPressureMeasurement, NominalMassFullState
from pneusus_hil.sim.scenario import daemon_static_pressure, scenario_from_mapping

RATE_HZ = 500.0
PERIOD_S = 1.0 / RATE_HZ
CORNER = PhysicalParameters()


def static_gauge_pa(mass_kg: float) -> float:
    car = PhysicalQuarterCar(CORNER, FlatRoad(), ConstantMass(mass_kg))
    return car.static_pressure_pa(mass_kg) - CORNER.atmospheric_pressure_pa


def corner_scenario(**spec: object):
    values = {"base": "bump", "plant": {"model": "physical"},
              "initial_state": {"bellow_pressure_pa": 0.0}, **spec}
    return scenario_from_mapping(values, None, "static-pressure-test")


def estimated() -> StaticPressureEstimator:
    return StaticPressureEstimator(daemon_static_pressure(corner_scenario()))


def test_zero_passes_the_reading_on_bit_for_bit() -> None:
    estimator = StaticPressureEstimator()
    assert estimator.settings.mode == "zero" and not estimator.estimating
    generator = random.Random(3)
    for _ in range(1000):
        value = generator.choice([generator.uniform(-3e5, 1.5e6), -0.0, 0.0, math.nan])
        result = estimator.update(value, generator.uniform(-0.1, 0.1), 0.0, PERIOD_S)
        assert result is value or (math.isnan(result) and math.isnan(value))
    assert estimator.static_pressure_pa == 0.0


@pytest.mark.parametrize("mass_kg", [420.0, 550.0, 700.0, 740.0])
def test_a_corner_at_rest_gives_the_static_pressure_of_any_load(mass_kg: float) -> None:
    """The rest state of an unknown load: height offsets from the tire, no deflection."""
    car = PhysicalQuarterCar(CORNER, FlatRoad(), ConstantMass(mass_kg))
    state = car.static_state(mass_kg)
    body_m, wheel_m, gauge_pa = car.sensor_values(0.0, state)
    estimator = estimated()
    for _ in range(200):
        deviation = estimator.update(gauge_pa, body_m, wheel_m, PERIOD_S)
    assert estimator.static_pressure_pa == pytest.approx(static_gauge_pa(mass_kg), rel=1e-12)
    assert deviation == pytest.approx(0.0, abs=1e-6)
    assert estimator.mass_kg == pytest.approx(mass_kg, rel=1e-12)


def test_a_repeated_sample_leaves_every_stage_where_it_was() -> None:
    """The emulator's pre-roll repeats the t = 0 frame until the daemon engages: the estimate
    after the run must not depend on how often."""
    generator = random.Random(11)
    samples = [(3e5 + generator.gauss(0.0, 2e4), generator.gauss(0.0, 0.01),
                generator.gauss(0.0, 0.005)) for _ in range(300)]
    once, repeated = estimated(), estimated()
    repeated.update(*samples[0], PERIOD_S)
    for _ in range(37):
        repeated.update(*samples[0], PERIOD_S)
    outputs_once = [once.update(*sample, PERIOD_S) for sample in samples]
    outputs_repeated = [repeated.update(*sample, PERIOD_S) for sample in samples]
    assert outputs_once == outputs_repeated  # exactly, not approximately


def test_a_sample_that_is_not_finite_holds_the_estimate() -> None:
    estimator = estimated()
    estimator.update(3e5, 0.0, 0.0, PERIOD_S)
    before = estimator.static_pressure_pa
    assert math.isnan(estimator.update(math.nan, 0.0, 0.0, PERIOD_S))
    estimator.update(3e5, math.inf, 0.0, PERIOD_S)
    assert estimator.static_pressure_pa == before and estimator.held_samples == 2
    assert estimator.update(3.1e5, 0.0, 0.0, PERIOD_S) > 0.0  # and it goes on


def _open_loop(scenario, voltage_v: float, **settings: float) -> tuple[np.ndarray, np.ndarray]:
    """Valve held at ``voltage_v``; the estimate (the corner's settings with ``settings``
    changed) fed with the corner's sensor readings (lag, noise), one per period. Returns
    (estimate, true static gauge pressure) per period."""
    stepper = PlantStepper(scenario, PERIOD_S)
    plant = stepper.plant
    estimator = StaticPressureEstimator(
        dataclasses.replace(daemon_static_pressure(scenario), **settings))
    estimates, truths = [], []
    while not stepper.finished and stepper.check():
        t_s = stepper.t_s
        body_m, wheel_m, gauge_pa = stepper.sensor_reading()
        estimator.update(gauge_pa, body_m, wheel_m, PERIOD_S)
        estimates.append(estimator.static_pressure_pa)
        truths.append(static_gauge_pa(plant.mass.mass_kg(t_s)))
        stepper.advance(voltage_v)
    assert stepper.divergence_time_s is None
    return np.array(estimates), np.array(truths)


@pytest.mark.parametrize(("initial_kg", "final_kg"), [(550.0, 700.0), (700.0, 450.0)])
def test_a_load_step_is_found_within_a_third_of_a_second(initial_kg: float,
                                                         final_kg: float) -> None:
    """Valve closed: the body sags (or rises) onto its new equilibrium and oscillates; the
    estimate must follow the step's 1.9-3.1 bar, not the oscillation."""
    scenario = corner_scenario(
        duration_s=3.0, road={"kind": "flat"},
        mass={"kind": "step", "initial_kg": initial_kg, "final_kg": final_kg,
              "step_time_s": 1.0})
    estimates, truths = _open_loop(scenario, 0.0)
    step_pa = abs(truths[-1] - truths[0])
    error = np.abs(estimates - truths)
    assert error[: round(1.0 * RATE_HZ)].max() < 0.01 * step_pa  # before: the load at rest
    after = round(1.35 * RATE_HZ)  # 0.35 s after the step
    assert error[after:].max() < 0.10 * step_pa
    assert error[round(2.0 * RATE_HZ):].max() < 0.01 * step_pa
    assert np.sqrt(np.mean(error[round(2.0 * RATE_HZ):] ** 2)) < 2e3


SLOW_ONLY = {"fast_time_constant_s": 0.0}
SWINGING_LOAD = {"kind": "sine", "mean_kg": 550.0, "amplitude_kg": 100.0,
                 "angular_frequency_rad_s": math.pi}


def test_the_fast_balance_follows_a_swinging_load_closer() -> None:
    """The paper's load, 550 + 100 sin(pi t) kg (+-2.1 bar at 0.5 Hz), valve closed: the slow
    balance alone lags it by about 3 tau (67 kPa RMS); with the fast one beside it (the
    default) the estimate follows it within 50 kPa RMS (the fast filter's own lag and the dead
    band)."""
    scenario = corner_scenario(duration_s=4.0, road={"kind": "flat"}, mass=SWINGING_LOAD)
    errors = {}
    for label, settings in (("slow", SLOW_ONLY), ("fast", {})):
        estimates, truths = _open_loop(scenario, 0.0, **settings)
        errors[label] = np.sqrt(np.mean((estimates - truths)[round(RATE_HZ):] ** 2))
    assert errors["slow"] > 5e4
    assert errors["fast"] < 0.8 * errors["slow"]


def test_the_fast_balance_leaves_a_constant_load_to_the_slow_one() -> None:
    """Within its dead band the fast balance changes nothing, bit for bit: a constant load at
    rest and over a 2 cm bump, with the corner's sensor noise (its departure from the slow
    balance stays below 5.4 kPa there, the band is 10 kPa)."""
    scenario = corner_scenario(duration_s=3.0, mass={"kind": "constant", "value_kg": 620.0},
                               road={"kind": "bump", "amplitude_m": 0.02, "length_m": 5.0,
                                     "speed_m_s": 10.0, "start_time_s": 1.0})
    slow, truths = _open_loop(scenario, 0.0, **SLOW_ONLY)
    fast, _ = _open_loop(scenario, 0.0)
    assert np.array_equal(slow, fast)
    assert np.abs(slow - truths).max() > 100.0  # the noise is there


def test_resting_on_the_bump_stop_keeps_the_load() -> None:
    """A valve stuck at -10 V drains the bellow onto the jounce stop: the stop carries the
    body, and the force balance with the corner's stop keeps the static pressure of the load."""
    estimates, truths = _open_loop(corner_scenario(duration_s=4.0, road={"kind": "flat"}),
                                   -10.0)
    assert estimates[-1] == pytest.approx(truths[-1], rel=0.02)
    assert np.abs(estimates - truths).max() < 0.05 * truths[0]


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["skyhook", "lqr"])
def test_controllers_on_the_estimate_lift_a_heavier_load_off_the_stop(controller: str) -> None:
    """550 -> 700 kg at 1 s on a flat road: the body falls 3-4 cm, to or near the jounce stop
    at -4 cm. A first design that held its estimate on the stops (the stop force outside its
    force balance) left sky-hook and LQR resting on the stop for the rest of the run; this one
    lets them lift the body as they do with the true deviation: 1 cm off the stop within 1.5 s,
    at the end within 10 mm of ride height and 6 mm of the height the true-deviation run ends
    at (the heavier load also compresses the tire 10 mm, which the weak height feedback of both
    leaves partly uncorrected)."""
    scenario = corner_scenario(duration_s=4.0, road={"kind": "flat"},
                               mass={"kind": "step", "initial_kg": 550.0, "final_kg": 700.0,
                                     "step_time_s": 1.0})
    path = EstimatedPressureMeasurement(daemon_static_pressure(scenario), PERIOD_S)
    runs = [run_closed_loop(scenario, make_controller(controller, scenario.controller, RATE_HZ),
                            RATE_HZ, measurement)
            for measurement in (path, NominalMassFullState())]
    assert all(run.divergence_time_s is None for run in runs)
    estimated, truth = ({name: run.series[name] for name in ("body_height_m", "wheel_height_m")}
                        for run in runs)
    deflection = estimated["body_height_m"] - estimated["wheel_height_m"]
    gap_m = CORNER.compression_stop_gap_m
    assert deflection[round(1.0 * RATE_HZ):].min() < -0.03  # it did fall
    assert deflection[round(2.5 * RATE_HZ):].min() > -gap_m + 0.01
    assert abs(deflection[-1]) < 0.01
    assert abs(estimated["body_height_m"][-1] - truth["body_height_m"][-1]) < 0.006
    assert np.sqrt(np.mean(np.square(path.errors_pa[round(2.0 * RATE_HZ):]))) < 3e3


@pytest.mark.slow
@pytest.mark.parametrize(("road", "limit_pa"), [
    ({"kind": "iso8608", "road_class": "B", "speed_m_s": 20.0, "seed": 1}, 2.5e3),
    ({"kind": "bump", "amplitude_m": 0.08, "length_m": 2.0, "speed_m_s": 20.0,
      "start_time_s": 1.0}, 3e3),
])
def test_roads_do_not_move_the_estimate(road: dict, limit_pa: float) -> None:
    """The body's inertia and the damper are inside the force balance, so a road (and the stop
    hits of an 8 cm bump at 20 m/s) barely moves the estimate: RMS error of the controllers'
    pressure a few kPa against deviations of a bar."""
    scenario = corner_scenario(duration_s=5.0, road=road,
                               mass={"kind": "constant", "value_kg": 620.0})
    path = EstimatedPressureMeasurement(daemon_static_pressure(scenario), PERIOD_S)
    run = run_closed_loop(scenario, make_controller("lqr", scenario.controller, RATE_HZ),
                          RATE_HZ, path)
    assert run.divergence_time_s is None
    errors = np.array(path.errors_pa[round(0.5 * RATE_HZ):])
    assert np.sqrt(np.mean(errors**2)) < limit_pa
    assert np.abs(run.series["bellow_pressure_pa"]).max() > 10 * limit_pa  # a real excitation


def test_settings_from_a_table_name_the_field() -> None:
    assert StaticPressureSettings.from_table({}) == StaticPressureSettings()
    settings = StaticPressureSettings.from_table(
        {"mode": "estimated", "bellow_area_m2": 0.005, "time_constant_s": 0.1})
    assert settings.mode == "estimated" and settings.bellow_area_m2 == 0.005
    assert (settings.fast_time_constant_s, settings.fast_dead_band_pa) == (0.03, 10e3)
    slow = StaticPressureSettings.from_table({"mode": "estimated", **SLOW_ONLY})
    assert slow.fast_time_constant_s == 0.0
    for values, field in (({"mode": "guess"}, "static_pressure.mode"),
                          ({"area": 1.0}, "static_pressure.area"),
                          ({"time_constant_s": 0.0}, "static_pressure.time_constant_s"),
                          ({"fast_time_constant_s": -0.01},
                           "static_pressure.fast_time_constant_s"),
                          ({"fast_dead_band_pa": -1.0}, "static_pressure.fast_dead_band_pa"),
                          ({"gravity_m_s2": "g"}, "static_pressure.gravity_m_s2")):
        with pytest.raises(ConfigError) as error:
            StaticPressureSettings.from_table(values, source="daemon.toml")
        assert error.value.field == field and "daemon.toml" in str(error.value)


def test_the_daemon_reference_of_a_scenario_is_its_corner_data() -> None:
    assert daemon_static_pressure(scenario_from_mapping({}, None, "paper")).mode == "zero"
    corner = corner_scenario(plant={"model": "physical", "suspension_stiffness_n_m": 18000.0})
    settings = daemon_static_pressure(corner)
    assert settings.mode == "estimated" and settings.suspension_stiffness_n_m == 18000.0
    assert settings.bellow_area_m2 == CORNER.bellow_area_m2


def test_step_mass_profile_changes_the_static_pressure_the_test_expects() -> None:
    """The truth used above: 150 kg more need 3.13 bar more at ride height."""
    profile = StepMass(550.0, 700.0, 1.0)
    change_pa = static_gauge_pa(profile.mass_kg(2.0)) - static_gauge_pa(profile.mass_kg(0.0))
    assert change_pa == pytest.approx(150.0 * CORNER.gravity_m_s2 / CORNER.bellow_area_m2)


@pytest.mark.parametrize("mass_kg", [550.0, 700.0])
def test_zero_mode_warns_when_the_first_readings_are_a_real_corners_static_pressure(
    mass_kg: float,
) -> None:
    # Found on the bench: the daemon's default ("zero", the paper corner) on the physical
    # corner vented it 2.7-4.5 cm low while ACTIVE, silently (README, Deployment).
    reference = StaticPressureEstimator(StaticPressureSettings(mode="zero"))
    gauge_pa = static_gauge_pa(mass_kg)
    for sample in range(9):
        assert reference.update(gauge_pa, 0.0, 0.0, PERIOD_S) == gauge_pa  # passed unchanged
        assert reference.zero_mode_warning == "" and reference.zero_mode_judging, sample
    reference.update(gauge_pa, 0.0, 0.0, PERIOD_S)
    assert not reference.zero_mode_judging
    assert f"at least {gauge_pa / 1e3:.0f} kPa" in reference.zero_mode_warning
    assert 'static_pressure.mode = "estimated"' in reference.zero_mode_warning
    reference.reset()  # a restart of the estimation does not take the warning back
    assert reference.zero_mode_warning


@pytest.mark.parametrize("readings_pa", [
    [50e3] * 20,                          # the paper scenario's start (x5(0) = 50 kPa)
    [300e3] * 9 + [100e3] + [300e3] * 10,  # one of the first ten within the paper corner's range
    [math.nan] * 5 + [0.0] * 20,          # non-finite samples do not count
    [-200e3, 350e3] * 10,                 # a paper corner on a rough road
])
def test_zero_mode_stays_quiet_on_a_paper_corner(readings_pa: list[float]) -> None:
    reference = StaticPressureEstimator(StaticPressureSettings(mode="zero"))
    for reading_pa in readings_pa:
        reference.update(reading_pa, 0.0, 0.0, PERIOD_S)
    assert reference.zero_mode_warning == ""


def test_only_the_first_readings_are_judged_and_estimated_mode_never_warns() -> None:
    zero = StaticPressureEstimator(StaticPressureSettings(mode="zero"))
    estimated = StaticPressureEstimator(StaticPressureSettings(mode="estimated"))
    for sample in range(30):
        reading_pa = 0.0 if sample < 10 else static_gauge_pa(550.0)
        zero.update(reading_pa, 0.0, 0.0, PERIOD_S)
        estimated.update(static_gauge_pa(550.0), 0.0, 0.0, PERIOD_S)
    assert zero.zero_mode_warning == "" and estimated.zero_mode_warning == ""
    assert not zero.zero_mode_judging and not estimated.zero_mode_judging
