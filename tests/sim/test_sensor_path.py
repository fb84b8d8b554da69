"""Issue 4 acceptance "Estimator": the daemon's measurement path against the full-state run.

The paper scenario (10 s) through :func:`run_hil_reference`: heights quantised to 10 um and the
pressure to 10 Pa by the CAN codec, the model-based estimator, the nominal sprung mass in the
controller, the safety gate and the 1 mV command quantisation. The reference is the offline
full-state run (true states and true mass, :func:`run_comparison`). Measured with the defaults
(sensor path / full state):

    controller  rate     ISO-Wk   TV     RMS u  saturated  velocity error
    proposed    1000 Hz  0.995    1.16   1.02   1.03       1.8 %
    proposed     500 Hz  1.003    1.15   1.02   1.04       1.9 %
    proposed     200 Hz  1.042    1.27   1.03   1.09       2.2 %
    cfc         1000 Hz  0.992    1.27   1.00   0.93       1.1 %
    cfc          500 Hz  0.960    1.18   1.00   0.95       1.2 %
    cfc          200 Hz  1.008    1.15   1.00   0.94       1.4 %

(The kinematic estimator gave TV 75x and ISO-Wk 1.21 for the proposed controller at 500 Hz.)
The settling time of the proposed controller is the exception: with the true states but the
nominal mass it is already 17-20 % shorter than with the true mass (its second overshoot stays
below rho_inf), so it is compared with that run, the one with the same knowledge of the mass.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pytest

from plant_emulator.model import QuarterCar, State
from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings
from pneusus_hil.sim import hil_reference
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for, run_comparison
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.sim.scenario import (
    daemon_height_noise_m,
    paper_scenario,
    scenario_from_mapping,
    with_plant_model,
)

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

RATES_HZ = (1000.0, 500.0, 200.0)
SETTLING_KEY = "settling_time_s"
TOTAL_VARIATION_KEY = "total_variation_valve_voltage_v"
WITHIN_TEN_PERCENT = (
    "rms_acceleration_iso_wk_m_s2",
    "rms_acceleration_paper_w_m_s2",
    "rms_body_displacement_m",
    "peak_body_displacement_m",
    "max_abs_rsd",
    "max_abs_rsd_after_skip",
    "max_abs_rtf",
    "ppf_min_margin_m",
    "rms_valve_voltage_v",
    "saturated_fraction",
)


@functools.cache
def _full_state(controller: str, rate_hz: float) -> dict[str, float]:
    return run_comparison(paper_scenario(), [controller], rate_hz).kpis[controller]


class _NominalMassFullState:
    """True states, but the mass left to the controller's nominal value."""

    def reset(self) -> None:
        """Stateless."""

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        return Measurement(*state, sprung_mass_kg=None)


@functools.cache
def _nominal_mass(controller: str, rate_hz: float) -> dict[str, float]:
    scenario = paper_scenario()
    run = run_closed_loop(scenario, make_controller(controller, scenario.controller, rate_hz),
                          rate_hz, _NominalMassFullState())
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)


@functools.cache
def _sensor_path(controller: str, rate_hz: float) -> tuple[dict[str, float], float]:
    """KPIs of the HIL reference run and its RMS body-velocity error / RMS true velocity."""
    scenario = paper_scenario()
    true_velocity: list[float] = []
    estimated_velocity: list[float] = []

    def observe(t_s: float, state: State, measurement: Measurement) -> None:
        true_velocity.append(state[1])
        estimated_velocity.append(measurement.body_velocity_m_s)

    run = run_hil_reference(scenario, controller, rate_hz, Codec.from_dbc(), observer=observe)
    assert run.divergence_time_s is None
    truth, estimate = np.array(true_velocity), np.array(estimated_velocity)
    ratio = math.sqrt(np.mean((estimate - truth) ** 2) / np.mean(truth**2))
    return compute_kpis(run.series, kpi_settings_for(scenario), None), ratio


CASES = [("proposed", rate) for rate in RATES_HZ] + [("cfc", 1000.0), ("cfc", 500.0)]


@pytest.mark.parametrize(("controller", "rate_hz"), CASES)
def test_every_kpi_within_ten_percent_of_the_full_state_run(
    controller: str, rate_hz: float
) -> None:
    sensor, _ = _sensor_path(controller, rate_hz)
    full = _full_state(controller, rate_hz)
    for key in WITHIN_TEN_PERCENT:
        assert sensor[key] == pytest.approx(full[key], rel=0.10), key
    assert sensor["ppf_violation_samples"] == full["ppf_violation_samples"] == 0.0
    assert sensor[TOTAL_VARIATION_KEY] <= 2.0 * full[TOTAL_VARIATION_KEY]
    assert sensor[SETTLING_KEY] <= 1.5
    assert math.isnan(sensor["divergence_time_s"]) and sensor["duration_s"] == full["duration_s"]
    if controller == "cfc":
        assert sensor[SETTLING_KEY] == pytest.approx(full[SETTLING_KEY], rel=0.10)


@pytest.mark.parametrize(("controller", "rate_hz"), CASES)
def test_body_velocity_error_within_five_percent(controller: str, rate_hz: float) -> None:
    _, ratio = _sensor_path(controller, rate_hz)
    assert ratio <= 0.05


@pytest.mark.parametrize("rate_hz", RATES_HZ)
def test_settling_is_set_by_the_unknown_mass_not_by_the_estimator(rate_hz: float) -> None:
    sensor, _ = _sensor_path("proposed", rate_hz)
    nominal = _nominal_mass("proposed", rate_hz)
    full = _full_state("proposed", rate_hz)
    assert nominal[SETTLING_KEY] < 0.9 * full[SETTLING_KEY]  # the mass alone: 17-20 % shorter
    assert sensor[SETTLING_KEY] == pytest.approx(nominal[SETTLING_KEY], rel=0.10)


def test_the_comparison_is_about_a_real_improvement() -> None:
    """With the kinematic estimator instead (its defaults), the valve chatters: TV 75x."""
    from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
    from pneusus_hil.daemon.safety_gate import SafetyGate
    from pneusus_hil.sim.measurement import SensorMeasurement

    scenario, codec, rate_hz = paper_scenario(), Codec.from_dbc(), 500.0
    gate = SafetyGate()
    path = SensorMeasurement(
        1.0 / rate_hz,
        lambda value: codec.quantize(SensorFrame, "body_height_m", value),
        lambda value: codec.quantize(SensorFrame, "bellow_pressure_pa", value),
    )
    run = run_closed_loop(
        scenario, make_controller("proposed", scenario.controller, rate_hz), rate_hz, path,
        actuator=lambda v: codec.quantize(ValveCommandFrame, "valve_voltage_v",
                                          gate.step(v, 1.0 / rate_hz, True).voltage_v),
    )
    kinematic = compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)
    full = _full_state("proposed", rate_hz)
    assert kinematic[TOTAL_VARIATION_KEY] > 50.0 * full[TOTAL_VARIATION_KEY]


def test_the_offline_sensor_path_guards_a_saturated_pressure_reading_as_the_daemon_does() -> None:
    """A 10 cm ramp over 20 m at 20 m/s on the paper plant: sky-hook's volume feed-forward vents
    while the deviation pressure passes the wire's -204 kPa, where the reading saturates. The
    daemon core stops venting there (``guard_pressure_range``); the offline sensor path
    (``suite --sensor-path``) did not, and its corner collapsed at 1.79 s while the daemon's
    ran on. Both now apply the same rule."""
    scenario = scenario_from_mapping(
        {
            "road": {"kind": "step", "amplitude_m": 0.10, "ramp_length_m": 20.0,
                     "speed_m_s": 20.0, "start_time_s": 1.0},
            "mass": {"kind": "constant", "value_kg": 550.0},
            "initial_state": {"body_height_m": 0.0, "body_velocity_m_s": 0.0,
                              "wheel_height_m": 0.0, "wheel_velocity_m_s": 0.0,
                              "bellow_pressure_pa": 0.0},
            "duration_s": 2.5,
        },
        None,
        "ramp",
    )
    codec = Codec.from_dbc()
    low_pa, _ = codec.limits(SensorFrame, "bellow_pressure_pa")
    result = run_hil_reference(scenario, "skyhook", 500.0, codec)
    assert result.divergence_time_s is None
    pressure_pa = result.series["bellow_pressure_pa"]
    assert np.min(pressure_pa) < low_pa  # the true pressure did leave the reading's range
    assert np.all(np.isfinite(result.series["valve_voltage_v"]))


def test_the_offline_sensor_path_is_told_the_physical_corners_sensor_noise() -> None:
    """The physical corner's heights carry 0.1 mm of noise (its sensor data); a daemon on it is
    configured with that (``height_noise_m``), and so is the offline sensor path. Told nothing,
    the estimator takes the noise for motion and the valve keeps working on a car at rest:
    proposed_road, 5 cm kerb at 10 m/s at 0.5 s, total variation per second 1199, 2783, 1669,
    2091, 2144, 1830 V untold against 990, 1885, 890, 162, 209, 234 V told (from 3 s on, at
    rest on the new level, 6,065 against 605 V)."""
    scenario = with_plant_model(
        scenario_from_mapping(
            {"road": {"kind": "step", "amplitude_m": 0.05, "ramp_length_m": 0.3,
                      "speed_m_s": 10.0, "start_time_s": 0.5},
             "mass": {"kind": "constant", "value_kg": 550.0},
             "duration_s": 6.0},
            None,
            "kerb",
        ),
        "physical",
    )
    assert daemon_height_noise_m(scenario) == pytest.approx(1e-4)
    assert daemon_height_noise_m(paper_scenario()) == 0.0
    codec = Codec.from_dbc()
    told = run_hil_reference(scenario, "proposed_road", 500.0, codec)
    untold = run_hil_reference(
        scenario, "proposed_road", 500.0, codec,
        estimator=ModelBasedEstimatorSettings.from_nominal(scenario.controller.nominal),
        validator=VelocityEstimatorSettings(),
    )
    work = {}
    for name, run in (("told", told), ("untold", untold)):
        settled = run.series["time_s"] >= 3.0  # the car at rest on the new level
        work[name] = float(np.sum(np.abs(np.diff(run.series["valve_voltage_v"][settled]))))
    assert work["told"] < 0.25 * work["untold"], work


@pytest.mark.parametrize(("controller", "road", "duration_s"), [
    ("cfc", {"kind": "step", "amplitude_m": 0.05, "ramp_length_m": 0.3, "speed_m_s": 10.0,
             "start_time_s": 0.5}, 3.0),
    ("proposed_road", {"kind": "step", "amplitude_m": 0.07, "ramp_length_m": 1.0,
                       "speed_m_s": 8.0, "start_time_s": 1.0, "plateau_length_m": 4.0}, 6.0),
])
def test_a_pressure_reading_at_its_limit_every_few_periods_does_not_make_the_estimate_run_away(
    controller: str, road: dict, duration_s: float,
) -> None:
    """A 5 cm kerb under CFC (it holds the body at x_d = 0, so the bellow sits near the wire's
    -204 kPa) and a 7 cm table-top hump under proposed_road, 500 Hz: the valve works against
    the limit and the pressure reading touches it every few periods. The estimator switched its
    gains between the in-range and the saturated mode at every touch, and that switching was
    unstable: the velocity estimates ran away (measured with ``saturated_hold_s = 0``: 2e11 m/s
    on the kerb, 7e30 m/s on the hump; the plant did not, and a lock-step daemon went SAFE on
    a funnel loss). The saturated mode now holds ``saturated_hold_s`` (0.05 s) after the last
    saturated sample: body-velocity errors 17 % (kerb, CFC) and 5 % (hump)."""
    scenario = scenario_from_mapping(
        {"road": road, "mass": {"kind": "constant", "value_kg": 550.0},
         "initial_state": {"body_height_m": 0.0, "body_velocity_m_s": 0.0,
                           "wheel_height_m": 0.0, "wheel_velocity_m_s": 0.0,
                           "bellow_pressure_pa": 0.0},
         "duration_s": duration_s},
        None,
        "limit",
    )
    codec = Codec.from_dbc()
    low_pa, _ = codec.limits(SensorFrame, "bellow_pressure_pa")
    result = run_hil_reference(scenario, controller, 500.0, codec)
    assert np.min(result.series["bellow_pressure_pa"]) <= low_pa + 24.0  # it reached the limit
    estimate = result.series["estimated_body_velocity_m_s"]
    assert np.max(np.abs(estimate)) < 2.0
    errors = velocity_estimation_errors(result.series)
    assert errors["body_velocity_estimation_error"] < 0.3


def test_an_estimate_that_runs_away_anyway_is_restarted_and_counted() -> None:
    """The safety net under the fix above: with the hold switched off
    (``saturated_hold_s = 0``, the unstable switching) the CFC kerb's estimate left what a
    corner can do; the model now restarts from the kinematic estimate when its body height is
    5 cm from the measurement or its body velocity beyond 5 m/s, so the estimate stays bounded
    and the restarts are counted (without the restart: 2e11 m/s). The worst seen in normal
    runs: 12 mm and 1.3 m/s (the physical corner's 12 cm bumps, into its bump stops)."""
    scenario = scenario_from_mapping(
        {"road": {"kind": "step", "amplitude_m": 0.05, "ramp_length_m": 0.3,
                  "speed_m_s": 10.0, "start_time_s": 0.5},
         "mass": {"kind": "constant", "value_kg": 550.0},
         "initial_state": {"body_height_m": 0.0, "body_velocity_m_s": 0.0,
                           "wheel_height_m": 0.0, "wheel_velocity_m_s": 0.0,
                           "bellow_pressure_pa": 0.0},
         "duration_s": 3.0},
        None,
        "kerb",
    )
    settings = ModelBasedEstimatorSettings.from_nominal(scenario.controller.nominal,
                                                        saturated_hold_s=0.0)
    estimators: list[ModelBasedEstimator] = []
    original = hil_reference.estimator_for

    def keep(*args: Any, **kwargs: Any) -> ModelBasedEstimator:
        estimator = original(*args, **kwargs)  # a compiled class: its __init__ stays its own
        estimators.append(estimator)
        return estimator

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(hil_reference, "estimator_for", keep)
        result = run_hil_reference(scenario, "cfc", 500.0, Codec.from_dbc(), estimator=settings)
    assert np.max(np.abs(result.series["estimated_body_velocity_m_s"])) < 5.0
    assert estimators[-1].implausible_restarts >= 1
    default = ModelBasedEstimatorSettings()
    assert (default.implausible_height_residual_m, default.implausible_velocity_m_s) == (0.05, 5.0)
