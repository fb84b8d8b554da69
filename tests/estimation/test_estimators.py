"""Estimators: the kinematic velocity estimator (acceptance on the paper scenario, reference
gains, invalid input) and the model-based estimator (design, smoothness, identification,
restarts, invalid input; its closed-loop acceptance is in ``tests/test_sensor_path.py``).

The acceptance runs simulate the plant in open loop (no closed-loop controller yet) from the
paper's initial state, x1(0) = 0.05 m and P_as(0) = 0.5e5 Pa, over the 0.02 m / 1 Hz sine road
with the paper's sprung mass 550 + 100 sin(pi t) kg, for 10 s, quantise both heights to 0.1 mm
and compare the estimated velocities with the true ones. Measured with the defaults (RMS error
/ RMS true velocity, body and wheel):

    rate     u = 0 V          u = 3 sin(2 pi 0.7 t) V   u = 3 sin, + 0.1 mm noise (body)
    1000 Hz  0.97 %, 3.6 %    0.82 %, 3.6 %             1.8 %
     500 Hz  1.21 %, 4.2 %    0.96 %, 4.2 %             2.2 %
     200 Hz  1.44 %, 4.9 %    1.19 %, 4.7 %             2.8 %
"""

from __future__ import annotations

import dataclasses
import functools
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_emulator.integrator import rk4_hold, substeps_for
from plant_emulator.model import QuarterCar
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import ConstantMass, MassProfile, SineMass
from plant_emulator.road import SineRoad
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation import (
    ModelBasedEstimator,
    ModelBasedEstimatorSettings,
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
    design_filter,
    steady_state_gain,
)
from pneusus_hil.estimation.model_based import DESIGN_CACHE_SIZE
from pneusus_hil.estimation.velocity import GAIN_CACHE_SIZE

RESOLUTION_M = 1e-4
DURATION_S = 10.0


def _no_voltage(t_s: float) -> float:
    return 0.0


def _test_voltage(t_s: float) -> float:
    return 3.0 * math.sin(2.0 * math.pi * 0.7 * t_s)


VOLTAGES = {"0V": _no_voltage, "3sin": _test_voltage}


@functools.cache
def _paper_run(rate_hz: int, voltage_name: str) -> tuple[tuple[float, ...], ...]:
    """Rows (body height, body velocity, wheel height, wheel velocity) of the open-loop run."""
    plant = QuarterCar(PlantParameters(), SineRoad(0.02, 1.0), SineMass())
    voltage = VOLTAGES[voltage_name]
    period_s = 1.0 / rate_hz
    substeps = substeps_for(period_s, 1e-3)
    state = (0.05, 0.0, 0.0, 0.0, 0.5e5)
    rows = []
    for index in range(round(DURATION_S * rate_hz) + 1):
        t_s = index * period_s
        rows.append(state[:4])
        state = rk4_hold(plant.derivative, t_s, state, voltage(t_s), period_s, substeps)
    return tuple(rows)


def _quantise(height_m: float) -> float:
    return round(height_m / RESOLUTION_M) * RESOLUTION_M


def _error_ratios(
    rate_hz: int, voltage_name: str, noise_m: float = 0.0
) -> tuple[float, float]:
    rows = _paper_run(rate_hz, voltage_name)
    estimator = VelocityEstimator(VelocityEstimatorSettings(height_noise_m=noise_m))
    noise = random.Random(7)
    body_error2 = body_true2 = wheel_error2 = wheel_true2 = 0.0
    for body_m, body_velocity, wheel_m, wheel_velocity in rows:
        estimate = estimator.update(
            _quantise(body_m + noise.gauss(0.0, noise_m)),
            _quantise(wheel_m + noise.gauss(0.0, noise_m)),
            1.0 / rate_hz,
        )
        body_error2 += (estimate.body_velocity_m_s - body_velocity) ** 2
        body_true2 += body_velocity**2
        wheel_error2 += (estimate.wheel_velocity_m_s - wheel_velocity) ** 2
        wheel_true2 += wheel_velocity**2
    return math.sqrt(body_error2 / body_true2), math.sqrt(wheel_error2 / wheel_true2)


@pytest.mark.slow
@pytest.mark.parametrize("voltage_name", sorted(VOLTAGES))
@pytest.mark.parametrize("rate_hz", [1000, 500, 200])
def test_paper_scenario_body_velocity_error_within_five_percent(
    rate_hz: int, voltage_name: str
) -> None:
    body_ratio, wheel_ratio = _error_ratios(rate_hz, voltage_name)
    assert body_ratio <= 0.05
    # Not an acceptance bound: guards the wheel tuning against regressions (measured 3.6-4.9 %).
    assert wheel_ratio <= 0.06


@pytest.mark.parametrize("rate_hz", [1000, 500, 200])
def test_paper_scenario_with_sensor_noise_tuned_for_it(rate_hz: int) -> None:
    body_ratio, _ = _error_ratios(rate_hz, "3sin", noise_m=1e-4)
    assert body_ratio <= 0.05


def test_the_simulated_run_really_moves_the_body() -> None:
    rows = _paper_run(500, "0V")
    rms_body_velocity = math.sqrt(sum(row[1] ** 2 for row in rows) / len(rows))
    assert 0.1 < rms_body_velocity < 0.3  # so that the 5 % bound is about a real signal


def _reference_gain(dt_s: float, jerk_psd: float, variance: float) -> np.ndarray:
    """Iterate the unscaled Riccati recursion to its fixed point (independent of the DARE)."""
    transition = np.array([[1.0, dt_s, dt_s**2 / 2.0], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    process = jerk_psd * np.array(
        [
            [dt_s**5 / 20.0, dt_s**4 / 8.0, dt_s**3 / 6.0],
            [dt_s**4 / 8.0, dt_s**3 / 3.0, dt_s**2 / 2.0],
            [dt_s**3 / 6.0, dt_s**2 / 2.0, dt_s],
        ]
    )
    covariance = np.eye(3) * 1e-2
    gain = np.zeros(3)
    for _ in range(20000):
        prior = transition @ covariance @ transition.T + process
        gain = prior[:, 0] / (prior[0, 0] + variance)
        covariance = prior - np.outer(gain, prior[0, :])
    return gain


@pytest.mark.parametrize(("dt_s", "jerk_psd"), [(1e-3, 1.0), (2e-3, 100.0), (5e-3, 10.0)])
def test_gain_matches_the_iterated_riccati_recursion(dt_s: float, jerk_psd: float) -> None:
    variance = RESOLUTION_M**2 / 12.0
    expected = _reference_gain(dt_s, jerk_psd, variance)
    assert steady_state_gain(dt_s, jerk_psd, variance) == pytest.approx(tuple(expected), rel=1e-6)


@pytest.mark.parametrize("rate_hz", [1000, 500, 200])
def test_body_velocity_delay_and_gain_at_one_hertz(rate_hz: int) -> None:
    """The documented delay table: the body velocity lags by under 0.2 ms at 1 Hz."""
    dt_s = 1.0 / rate_hz
    gain = np.array(steady_state_gain(dt_s, 1.0, RESOLUTION_M**2 / 12.0)).reshape(3, 1)
    transition = np.array([[1.0, dt_s, dt_s**2 / 2.0], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    closed = (np.eye(3) - gain @ np.array([[1.0, 0.0, 0.0]])) @ transition
    omega = 2.0 * math.pi * 1.0
    z = np.exp(1j * omega * dt_s)
    velocity_per_height = np.linalg.solve(z * np.eye(3) - closed, gain * z)[1, 0]
    relative = velocity_per_height / (1j * omega)
    assert abs(relative) == pytest.approx(1.0, abs=0.012)
    assert 0.0 < -np.angle(relative) / omega < 0.2e-3


def _run(estimator: VelocityEstimator, heights: list[tuple[float, float]], dt_s: float):
    return [estimator.update(body, wheel, dt_s) for body, wheel in heights]


def test_constant_acceleration_is_tracked_without_steady_state_error() -> None:
    estimator = VelocityEstimator()
    dt_s = 2e-3
    estimate = None
    for index in range(500):  # 1 s, staying inside maximum_abs_height_m
        t_s = index * dt_s
        estimate = estimator.update(0.3 * t_s + 0.5 * t_s**2, -0.1 * t_s, dt_s)
    assert estimate is not None
    t_s = 499 * dt_s
    assert estimate.body_velocity_m_s == pytest.approx(0.3 + t_s, abs=1e-9)
    assert estimate.body_acceleration_m_s2 == pytest.approx(1.0, abs=1e-6)
    assert estimate.wheel_velocity_m_s == pytest.approx(-0.1, abs=1e-9)
    assert estimate.settled


def test_a_start_on_a_moving_body_converges_although_far_from_the_prediction() -> None:
    dt_s = 2e-3
    # From rest, the prediction error on a 1 m/s ramp peaks at about 4.2 mm before settling:
    # the innovation limit (3 mm here) must not apply until the axis has settled.
    estimator = VelocityEstimator(VelocityEstimatorSettings(maximum_innovation_m=0.003))
    estimates = _run(estimator, [(-0.5 + 1.0 * k * dt_s, 0.0) for k in range(200)], dt_s)
    assert all(estimate.body_sample_accepted for estimate in estimates)
    assert estimates[-1].body_velocity_m_s == pytest.approx(1.0, abs=1e-6)


def test_first_sample_starts_at_rest_and_settles_after_the_settling_time() -> None:
    estimator = VelocityEstimator(VelocityEstimatorSettings(settling_time_s=0.01))
    first = estimator.update(0.05, -0.01, 2e-3)
    assert (first.body_height_m, first.wheel_height_m) == (0.05, -0.01)
    assert (first.body_velocity_m_s, first.wheel_velocity_m_s) == (0.0, 0.0)
    flags = [estimator.update(0.05, -0.01, 2e-3).settled for _ in range(6)]
    assert flags == [False, False, False, False, True, True]


@pytest.mark.parametrize(
    "bad_height_m", [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1.0000001, 1.5]
)
def test_invalid_body_height_holds_the_body_and_flags_it(bad_height_m: float) -> None:
    estimator = VelocityEstimator()
    heights = [(0.001 * k, 0.0005 * k) for k in range(50)]
    before = _run(estimator, heights, 2e-3)[-1]
    after = estimator.update(bad_height_m, 0.0005 * 50, 2e-3)
    assert not after.body_sample_accepted and after.wheel_sample_accepted
    assert after.body_velocity_m_s == before.body_velocity_m_s
    assert after.body_height_m == before.body_height_m
    assert after.wheel_height_m != before.wheel_height_m
    assert estimator.rejected_body_samples == 1 and estimator.rejected_wheel_samples == 0


def test_height_at_the_plausibility_limit_is_accepted() -> None:
    estimator = VelocityEstimator()
    assert estimator.update(1.0, -1.0, 2e-3).body_sample_accepted


def test_short_gap_is_bridged_by_prediction_long_gap_restarts() -> None:
    dt_s = 2e-3
    estimator = VelocityEstimator()
    _run(estimator, [(0.1 * k * dt_s, 0.0) for k in range(200)], dt_s)
    for _ in range(10):  # 20 ms without body samples, below maximum_gap_s = 50 ms
        estimator.update(math.nan, 0.0, dt_s)
    resumed = estimator.update(0.1 * 210 * dt_s, 0.0, dt_s)
    assert resumed.body_sample_accepted
    assert resumed.body_velocity_m_s == pytest.approx(0.1, abs=1e-6)
    assert resumed.settled
    for _ in range(30):  # 60 ms: longer than maximum_gap_s
        estimator.update(math.nan, 0.0, dt_s)
    restarted = estimator.update(0.1 * 241 * dt_s, 0.0, dt_s)
    assert restarted.body_sample_accepted
    assert restarted.body_velocity_m_s == 0.0
    assert restarted.body_height_m == 0.1 * 241 * dt_s
    assert not restarted.settled


def test_spike_beyond_the_innovation_limit_is_rejected_and_a_lasting_jump_restarts() -> None:
    dt_s = 2e-3
    estimator = VelocityEstimator()
    before = _run(estimator, [(0.0, 0.0)] * 100, dt_s)[-1]
    spike = estimator.update(0.0201, 0.0, dt_s)
    assert not spike.body_sample_accepted
    assert spike.body_velocity_m_s == before.body_velocity_m_s
    inside = estimator.update(0.0199, 0.0, dt_s)
    assert inside.body_sample_accepted
    estimator = VelocityEstimator(VelocityEstimatorSettings(maximum_gap_s=0.051))
    _run(estimator, [(0.0, 0.0)] * 100, dt_s)
    jumped = _run(estimator, [(0.1, 0.0)] * 26, dt_s)
    assert [e.body_sample_accepted for e in jumped] == [False] * 25 + [True]
    assert jumped[-1].body_height_m == 0.1


def test_a_fast_motion_the_next_sample_confirms_is_reacquired_not_locked_out() -> None:
    """The wheel hits a kerb at 200 Hz: from rest to 5 m/s between two samples. The first
    sample (2.5 cm off the prediction of rest) is rejected; the next one lies on the same
    bounded-acceleration path as the last accepted and the rejected one, so the axis
    re-acquires on the three (velocity 5 m/s) instead of holding the prediction of rest and
    rejecting every sample until the gap limit, as the code before re-acquisition did)."""
    dt_s = 5e-3
    estimator = VelocityEstimator()
    _run(estimator, [(0.0, 0.0)] * 40, dt_s)
    moving = _run(estimator, [(0.0, 0.025 * k) for k in range(1, 11)], dt_s)
    assert [e.wheel_sample_accepted for e in moving] == [False] + [True] * 9
    assert moving[1].wheel_velocity_m_s == pytest.approx(5.0)
    assert moving[-1].wheel_velocity_m_s == pytest.approx(5.0, rel=1e-3)
    assert moving[-1].wheel_height_m == pytest.approx(0.25, abs=1e-4)
    assert all(e.body_sample_accepted for e in moving)


@pytest.mark.parametrize(
    "bad_dt_s", [math.nan, math.inf, -math.inf, 0.0, -0.0, -2e-3, 9.9e-5, 5e-324]
)
def test_invalid_sample_period_rejects_both_samples(bad_dt_s: float) -> None:
    estimator = VelocityEstimator()
    before = _run(estimator, [(0.001 * k, 0.002 * k) for k in range(20)], 2e-3)[-1]
    after = estimator.update(0.021, 0.042, bad_dt_s)
    assert not after.body_sample_accepted and not after.wheel_sample_accepted
    assert after.body_height_m == before.body_height_m
    assert after.wheel_velocity_m_s == before.wheel_velocity_m_s
    assert estimator.update(0.021, 0.042, 2e-3).body_sample_accepted


def test_huge_sample_period_restarts_instead_of_predicting() -> None:
    estimator = VelocityEstimator()
    _run(estimator, [(0.001 * k, 0.0) for k in range(20)], 2e-3)
    after = estimator.update(0.3, 0.2, 1e300)
    assert after.body_sample_accepted and after.body_height_m == 0.3
    assert after.body_velocity_m_s == 0.0 and not after.settled


@pytest.mark.slow
def test_minimum_sample_period_is_accepted_and_gain_cache_stays_bounded() -> None:
    estimator = VelocityEstimator()
    estimator.update(0.0, 0.0, 1e-4)
    assert estimator.update(1e-6, 0.0, 1e-4).body_sample_accepted
    for index in range(3 * GAIN_CACHE_SIZE):
        estimate = estimator.update(0.0, 0.0, 1e-3 + index * 1e-5)
        assert estimate.body_sample_accepted
    assert len(estimator._body._gains) == GAIN_CACHE_SIZE


def test_reset_forgets_state_and_counters() -> None:
    estimator = VelocityEstimator()
    _run(estimator, [(0.001 * k, 0.0) for k in range(50)] + [(math.nan, 0.0)], 2e-3)
    estimator.reset()
    assert estimator.rejected_body_samples == 0
    first = estimator.update(0.2, 0.1, 2e-3)
    assert first.body_height_m == 0.2 and first.body_velocity_m_s == 0.0
    assert not first.settled


_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(_ANY_FLOAT, st.floats(-1.0, 1.0)),
            st.one_of(_ANY_FLOAT, st.floats(-1.0, 1.0)),
            st.one_of(_ANY_FLOAT, st.sampled_from([1e-3, 2e-3, 5e-3]), st.floats(1e-4, 0.1)),
        ),
        max_size=60,
    )
)
def test_estimate_is_always_finite(samples: list[tuple[float, float, float]]) -> None:
    estimator = VelocityEstimator()
    for body_m, wheel_m, dt_s in samples:
        estimate = estimator.update(body_m, wheel_m, dt_s)
        assert isinstance(estimate, VelocityEstimate)
        values = (
            estimate.body_velocity_m_s,
            estimate.wheel_velocity_m_s,
            estimate.body_height_m,
            estimate.wheel_height_m,
            estimate.body_acceleration_m_s2,
            estimate.wheel_acceleration_m_s2,
        )
        assert all(math.isfinite(value) for value in values)


def test_settings_from_table_and_errors() -> None:
    settings_ = VelocityEstimatorSettings.from_table(
        {"body_jerk_psd_m2_s5": 3, "height_noise_m": 0}
    )
    assert settings_.body_jerk_psd_m2_s5 == 3.0 and settings_.wheel_jerk_psd_m2_s5 == 100.0
    with pytest.raises(ConfigError) as unknown:
        VelocityEstimatorSettings.from_table({"body_jerk": 3}, source="a.toml")
    assert unknown.value.field == "estimator.body_jerk" and unknown.value.source == "a.toml"
    with pytest.raises(ConfigError) as bad:
        VelocityEstimatorSettings.from_table({"maximum_gap_s": 0.0})
    assert bad.value.field == "estimator.maximum_gap_s"
    with pytest.raises(ConfigError) as combination:
        VelocityEstimatorSettings.from_table({"height_resolution_m": 0.0, "height_noise_m": 0.0})
    assert combination.value.field == "estimator"


@pytest.mark.parametrize(
    "arguments",
    [
        {"height_resolution_m": 0.0},
        {"body_jerk_psd_m2_s5": 0.0},
        {"wheel_jerk_psd_m2_s5": -1.0},
        {"minimum_dt_s": 0.0},
        {"minimum_dt_s": 0.05},
    ],
)
def test_settings_reject_inconsistent_values(arguments: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        VelocityEstimatorSettings(**arguments)


# --- model-based estimator ---------------------------------------------------------------
WIRE_HEIGHT_M = 1e-5
WIRE_PRESSURE_PA = 10.0


@functools.cache
def _open_loop_with_pressure(
    rate_hz: int, voltage_name: str, stiffness_n_m: float = 3000.0, mass_kg: float | None = None
) -> tuple[tuple[float, ...], ...]:
    """Full states (z_s, z_s', z_u, z_u', P) of the open-loop paper run (see the module doc)."""
    mass: MassProfile = SineMass() if mass_kg is None else ConstantMass(mass_kg)
    plant = QuarterCar(PlantParameters(pneumatic_stiffness_n_m=stiffness_n_m),
                       SineRoad(0.02, 1.0), mass)
    voltage = VOLTAGES[voltage_name]
    period_s = 1.0 / rate_hz
    substeps = substeps_for(period_s, 1e-3)
    state = (0.05, 0.0, 0.0, 0.0, 0.5e5)
    rows = []
    for index in range(round(DURATION_S * rate_hz) + 1):
        t_s = index * period_s
        rows.append(state)
        state = rk4_hold(plant.derivative, t_s, state, voltage(t_s), period_s, substeps)
    return tuple(rows)


def _wire(value: float, step: float) -> float:
    return round(value / step) * step


def _feed(estimator: ModelBasedEstimator, rows, dt_s: float) -> list[VelocityEstimate]:
    return [
        estimator.update(_wire(row[0], WIRE_HEIGHT_M), _wire(row[2], WIRE_HEIGHT_M), dt_s,
                         bellow_pressure_pa=_wire(row[4], WIRE_PRESSURE_PA))
        for row in rows
    ]


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [1000, 500, 200])
def test_design_is_the_fixed_point_of_the_riccati_recursion_and_stable(rate_hz: int) -> None:
    settings_ = ModelBasedEstimatorSettings()
    design = design_filter(settings_, 1.0 / rate_hz)
    transition, output = design.transition, design.filtered_output
    size = len(transition)
    noise = np.zeros((size, size))
    # Independent of the DARE: iterate the Riccati recursion from a diffuse start.
    _, noise_model = _van_loan_reference(settings_, 1.0 / rate_hz)
    noise[: len(noise_model), : len(noise_model)] = noise_model
    variance = np.diag([settings_.body_filtered_height_variance_m2,
                        settings_.wheel_filtered_height_variance_m2])
    covariance = np.eye(size) * 1e-6
    for _ in range(round(6.0 * rate_hz)):  # 6 s: the slowest pole is at 16 rad/s
        prior = transition @ covariance @ transition.T + noise
        gain = prior @ output.T @ np.linalg.inv(output @ prior @ output.T + variance)
        covariance = prior - gain @ output @ prior
    np.testing.assert_allclose(design.filtered_gain, gain, rtol=1e-5, atol=1e-9)
    assert design.spectral_radius < 1.0
    assert 10.0 < design.slowest_error_pole_rad_s < 30.0
    assert len(design.acquisition_gains) == round(settings_.acquisition_time_s * rate_hz)


def _van_loan_reference(settings_: ModelBasedEstimatorSettings, dt_s: float):
    """Transition and process noise by a fine Riemann sum of the continuous model."""
    from scipy.linalg import expm

    from pneusus_hil.estimation.model_design import continuous_model

    a, _, q, _ = continuous_model(settings_)
    steps = 200
    transition = expm(a * dt_s)
    noise = np.zeros_like(a)
    for index in range(steps):
        phi = expm(a * (index + 0.5) * dt_s / steps)
        noise += phi @ q @ phi.T * dt_s / steps
    return transition, noise


def test_filter_lags_take_the_new_value_of_the_lag_before() -> None:
    """A height step reaches the correction in the same sample (no pure delay)."""
    settings_ = ModelBasedEstimatorSettings(acquisition_time_s=0.0)
    steady = ModelBasedEstimator(settings_)
    stepped = ModelBasedEstimator(settings_)
    for _ in range(100):
        steady.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
        stepped.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
    quiet = steady.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
    moved = stepped.update(1e-3, 0.0, 2e-3, bellow_pressure_pa=0.0)
    assert moved.body_velocity_m_s > quiet.body_velocity_m_s + 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("voltage_name", sorted(VOLTAGES))
@pytest.mark.parametrize("rate_hz", [1000, 500, 200])
def test_open_loop_error_and_the_noise_the_controller_differentiates(
    rate_hz: int, voltage_name: str
) -> None:
    """Against the kinematic filter on the same 10 um heights: the second difference of the
    height error and the first difference of the velocity error, after 2 s. Measured ratios
    0.02-0.16 and 0.10-0.24; velocity error 1.3-1.7 % (kinematic 0.2-0.4 %)."""
    rows = _open_loop_with_pressure(rate_hz, voltage_name)
    dt_s = 1.0 / rate_hz
    model = _feed(ModelBasedEstimator(), rows, dt_s)
    kinematic_estimator = VelocityEstimator(VelocityEstimatorSettings(height_resolution_m=1e-5))
    kinematic = [kinematic_estimator.update(_wire(r[0], WIRE_HEIGHT_M), _wire(r[2], WIRE_HEIGHT_M),
                                            dt_s) for r in rows]
    true_height = np.array([row[0] for row in rows])
    true_velocity = np.array([row[1] for row in rows])
    after = slice(round(2.0 * rate_hz), None)

    def noise(estimates: list[VelocityEstimate]) -> tuple[float, float]:
        height = np.array([e.body_height_m for e in estimates]) - true_height
        velocity = np.array([e.body_velocity_m_s for e in estimates]) - true_velocity
        return (float(np.std(np.diff(height[after], 2))) / dt_s**2,
                float(np.std(np.diff(velocity[after]))) / dt_s)

    (model_h, model_v), (kinematic_h, kinematic_v) = noise(model), noise(kinematic)
    assert model_h < 0.2 * kinematic_h
    assert model_v < 0.3 * kinematic_v
    velocity = np.array([e.body_velocity_m_s for e in model])
    error = math.sqrt(np.mean((velocity - true_velocity) ** 2) / np.mean(true_velocity**2))
    assert error <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("stiffness_n_m", [0.0, 3000.0, 6000.0])
def test_pneumatic_stiffness_is_identified_at_the_nominal_mass(stiffness_n_m: float) -> None:
    rows = _open_loop_with_pressure(500, "0V", stiffness_n_m, 550.0)
    estimator = ModelBasedEstimator()
    _feed(estimator, rows, 2e-3)
    assert estimator.stiffness_n_m == pytest.approx(stiffness_n_m, abs=0.02 * 3000.0)


def test_restart_after_a_frozen_pre_roll_equals_a_fresh_start() -> None:
    """The lock-step property the daemon relies on: the emulator repeats the t = 0 frame
    until the daemon engages; restart() then makes the model start as the offline run's."""
    rows = _open_loop_with_pressure(500, "3sin")
    dt_s = 2e-3
    fresh = _feed(ModelBasedEstimator(), rows[:300], dt_s)
    daemon = ModelBasedEstimator()
    frozen = _feed(daemon, [rows[0]] * 80, dt_s)
    assert frozen[-1].settled
    assert frozen[-1].body_velocity_m_s != 0.0  # the frozen plant confused the model
    restarted = daemon.restart()
    assert restarted == dataclasses.replace(fresh[0], settled=True)
    later = _feed(daemon, rows[1:300], dt_s)
    for ours, theirs in zip(later, fresh[1:], strict=True):
        assert dataclasses.replace(ours, settled=False) == dataclasses.replace(
            theirs, settled=False)


def test_lost_frames_hold_the_estimate_and_the_next_sample_predicts_over_the_gap() -> None:
    rows = _open_loop_with_pressure(500, "3sin")
    dt_s = 2e-3
    reference = _feed(ModelBasedEstimator(), rows[:1200], dt_s)
    estimator = ModelBasedEstimator()
    before = _feed(estimator, rows[:1000], dt_s)[-1]
    held = [estimator.update(math.nan, math.nan, dt_s) for _ in range(2)]  # the daemon's hold
    assert all(not e.body_sample_accepted and not e.wheel_sample_accepted for e in held)
    assert all(dataclasses.replace(e, body_sample_accepted=True, wheel_sample_accepted=True)
               == before for e in held)
    resumed = _feed(estimator, rows[1002:1200], dt_s)
    assert resumed[0].body_velocity_m_s == pytest.approx(reference[1002].body_velocity_m_s,
                                                         abs=2e-3)
    assert resumed[-1].body_velocity_m_s == pytest.approx(reference[-1].body_velocity_m_s,
                                                          abs=2e-4)
    assert estimator.rejected_body_samples == 2


def test_a_kinematic_restart_restarts_the_model() -> None:
    rows = _open_loop_with_pressure(500, "3sin")
    estimator = ModelBasedEstimator()
    _feed(estimator, rows[:500], 2e-3)
    for _ in range(30):  # 60 ms without samples: longer than the kinematic maximum_gap_s
        estimator.update(math.nan, math.nan, 2e-3)
    restarted = _feed(estimator, rows[530:531], 2e-3)[0]
    assert (restarted.body_velocity_m_s, restarted.wheel_velocity_m_s) == (0.0, 0.0)
    assert restarted.body_height_m == _wire(rows[530][0], WIRE_HEIGHT_M)
    assert estimator.stiffness_n_m == 0.0 and not restarted.settled


def test_non_finite_pressure_holds_the_last_pressure() -> None:
    rows = _open_loop_with_pressure(500, "3sin")[:400]
    held = ModelBasedEstimator()
    repeated = ModelBasedEstimator()
    _feed(held, rows, 2e-3)
    _feed(repeated, rows, 2e-3)
    last_pa = _wire(rows[-1][4], WIRE_PRESSURE_PA)
    for pressure_pa, row in zip((math.nan, math.inf, last_pa), rows[-3:], strict=True):
        heights = (_wire(row[0], WIRE_HEIGHT_M), _wire(row[2], WIRE_HEIGHT_M))
        assert held.update(*heights, 2e-3, bellow_pressure_pa=pressure_pa) == repeated.update(
            *heights, 2e-3, bellow_pressure_pa=last_pa)


def test_before_any_valid_sample_the_kinematic_estimate_is_returned() -> None:
    estimator = ModelBasedEstimator()
    nothing = estimator.update(math.nan, 0.0, 2e-3, bellow_pressure_pa=1e4)
    assert not nothing.body_sample_accepted and nothing.body_velocity_m_s == 0.0
    assert estimator.restart() == estimator.kinematic.update(math.nan, 0.0, 2e-3)
    assert estimator.stiffness_n_m == 0.0 and estimator.road_height_m == 0.0


@pytest.mark.slow
def test_design_cache_stays_bounded() -> None:
    estimator = ModelBasedEstimator()
    estimator.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
    for index in range(2 * DESIGN_CACHE_SIZE):
        assert estimator.update(0.0, 0.0, 2e-3 + index * 1e-4).body_sample_accepted
    assert len(estimator._designs) == DESIGN_CACHE_SIZE


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(_ANY_FLOAT, st.floats(-0.2, 0.2)),
            st.one_of(_ANY_FLOAT, st.floats(-0.2, 0.2)),
            st.one_of(_ANY_FLOAT, st.floats(-2e5, 4e5)),
            st.one_of(_ANY_FLOAT, st.just(2e-3)),
        ),
        max_size=40,
    )
)
def test_model_based_estimate_is_always_finite(
    samples: list[tuple[float, float, float, float]],
) -> None:
    estimator = ModelBasedEstimator()
    for body_m, wheel_m, pressure_pa, dt_s in samples:
        estimate = estimator.update(body_m, wheel_m, dt_s, bellow_pressure_pa=pressure_pa)
        values = (
            estimate.body_velocity_m_s, estimate.wheel_velocity_m_s, estimate.body_height_m,
            estimate.wheel_height_m, estimate.body_acceleration_m_s2,
            estimate.wheel_acceleration_m_s2,
        )
        assert all(math.isfinite(value) for value in values)


@pytest.mark.parametrize(
    "arguments",
    [
        {"sprung_mass_kg": 0.0},
        {"body_filter_bandwidth_rad_s": -1.0},
        {"body_filtered_height_variance_m2": 0.0},
        {"acquisition_time_s": -0.1},
        {"height_resolution_m": 0.0},
        {"filter_order": 7},
        {"minimum_stiffness_n_m": 100.0},
    ],
)
def test_model_based_settings_reject_inconsistent_values(arguments: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        ModelBasedEstimatorSettings(**arguments)


def _wheel_hump_m(t_s: float, height_m: float = 0.06, length_s: float = 0.1) -> float:
    """A wheel lifted over a cosine hump from 1 s (peak acceleration
    height_m / 2 * (2 pi / length_s)^2, 118 m/s^2 with the defaults)."""
    if not 1.0 <= t_s <= 1.0 + length_s:
        return 0.0
    return 0.5 * height_m * (1.0 - math.cos(2.0 * math.pi * (t_s - 1.0) / length_s))


def test_a_wheel_hump_at_50_hz_is_motion_not_a_fault() -> None:
    # At 50 Hz a 6 cm x 0.1 s wheel hump misses the constant-acceleration prediction by more
    # than the fixed 2 cm; the bound grows with the period (maximum_acceleration_m_s2 dt^2 =
    # 8 cm), so every sample is accepted and the estimate stays settled.
    dt_s = 0.02
    estimator = VelocityEstimator()
    estimates = _run(estimator, [(0.0, _wheel_hump_m(k * dt_s)) for k in range(100)], dt_s)
    assert estimator.rejected_wheel_samples == 0
    assert estimator.starts == 2  # the first sample of each axis, no restart
    assert all(estimate.settled for estimate in estimates[10:])


def test_the_fixed_innovation_bound_still_decides_at_fast_rates() -> None:
    # The same acceleration limit allows 0.8 mm at 500 Hz: the 2 cm bound decides, and a
    # 2.5 cm one-sample spike is rejected there as before, but passes at 50 Hz.
    for dt_s, accepted in ((2e-3, False), (0.02, True)):
        estimator = VelocityEstimator()
        _run(estimator, [(0.0, 0.0)] * 100, dt_s)
        assert estimator.update(0.0, 0.025, dt_s).wheel_sample_accepted is accepted
    with pytest.raises(ConfigError, match="maximum_acceleration_m_s2"):
        VelocityEstimatorSettings.from_table({"maximum_acceleration_m_s2": -1.0})
