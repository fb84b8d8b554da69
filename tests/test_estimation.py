"""Velocity estimator: acceptance on the paper scenario, reference gains, invalid input.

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
from plant_emulator.profiles import SineMass
from plant_emulator.road import SineRoad
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation import (
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
    steady_state_gain,
)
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
