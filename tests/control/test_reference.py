"""The reference x_d(t): exact ZOH low-pass of the wheel height, sine and constant references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneusus_hil.control.reference import (
    ConstantReference,
    ReferenceSample,
    ReferenceSettings,
    RoadFollowingReference,
    SineReference,
    make_reference,
)


def _step_response(t_s: np.ndarray, omega: float, damping: float) -> tuple[np.ndarray, ...]:
    """Analytic unit-step response of w^2 / (s^2 + 2 d w s + w^2): height, velocity (d < 1)."""
    damped = omega * math.sqrt(1.0 - damping * damping)
    decay = np.exp(-damping * omega * t_s)
    height = 1.0 - decay * (
        np.cos(damped * t_s) + damping * omega / damped * np.sin(damped * t_s)
    )
    velocity = decay * omega * omega / damped * np.sin(damped * t_s)
    return height, velocity


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 200.0])
def test_road_following_filter_is_the_exact_zoh_discretisation(rate_hz: float) -> None:
    """A held unit step in the wheel height: every sample equals the continuous response."""
    period_s = 1.0 / rate_hz
    reference = RoadFollowingReference(cutoff_hz=1.0, damping=0.7, period_s=period_s)
    reference.step(0.0, 0.0, 0.0)  # starts on the wheel at 0
    samples = [reference.step(k * period_s, 1.0, 0.0) for k in range(1, round(3.0 * rate_hz))]
    # The step is applied from the first sample on, so sample k has seen (k - 1) held periods.
    t_s = np.arange(len(samples)) * period_s
    height, velocity = _step_response(t_s, 2.0 * math.pi, 0.7)
    assert np.max(np.abs([s.height_m for s in samples] - height)) < 1e-12
    assert np.max(np.abs([s.velocity_m_s for s in samples] - velocity)) < 1e-11


def test_road_following_derivatives_come_from_the_filter_state() -> None:
    """x_d'' and x_d''' agree with finite differences of x_d' and x_d'' on a smooth input.

    The state is driven by the held input while x_d'' uses the present one, so they agree to
    first order in the period: the tolerances are w^2 max|input rate| dt and the like."""
    period_s = 1e-3
    reference = RoadFollowingReference(cutoff_hz=1.0, damping=0.7, period_s=period_s)
    samples = []
    for k in range(4000):
        t_s = k * period_s
        wheel = 0.02 * math.sin(2.0 * math.pi * 0.7 * t_s)
        wheel_velocity = 0.02 * 2.0 * math.pi * 0.7 * math.cos(2.0 * math.pi * 0.7 * t_s)
        samples.append(reference.step(t_s, wheel, wheel_velocity))
    velocity = np.array([s.velocity_m_s for s in samples])
    acceleration = np.array([s.acceleration_m_s2 for s in samples])
    jerk = np.array([s.jerk_m_s3 for s in samples])
    tail = slice(2000, -2)
    omega, input_rate = 2.0 * math.pi, 0.02 * 2.0 * math.pi * 0.7
    tolerance = omega * omega * input_rate * period_s
    assert np.allclose(np.gradient(velocity, period_s)[tail], acceleration[tail], atol=tolerance)
    assert np.allclose(np.gradient(acceleration, period_s)[tail], jerk[tail], atol=15 * tolerance)
    assert np.max(np.abs(jerk[tail])) > 0.1  # the check is not trivially satisfied


def test_road_following_starts_on_the_wheel_without_a_step_and_keeps_the_offset() -> None:
    reference = RoadFollowingReference(1.0, 0.7, 2e-3, offset_m=0.01)
    first = reference.step(0.0, 0.03, 0.5)
    assert first.height_m == pytest.approx(0.04)
    assert first.velocity_m_s == 0.0 and first.acceleration_m_s2 == 0.0
    reference.reset()
    assert reference.step(0.0, -0.02, 0.0).height_m == pytest.approx(-0.01)


def test_sine_reference_has_exact_derivatives() -> None:
    reference = SineReference(0.005, 0.01, 0.5)
    h = 1e-5
    for t_s in (0.0, 0.3, 1.7):
        sample = reference.step(t_s, 0.0, 0.0)
        later, earlier = reference.step(t_s + h, 0.0, 0.0), reference.step(t_s - h, 0.0, 0.0)
        assert sample.height_m == pytest.approx(0.005 + 0.01 * math.sin(math.pi * t_s))
        assert sample.velocity_m_s == pytest.approx(
            (later.height_m - earlier.height_m) / (2 * h), rel=1e-6, abs=1e-12)
        assert sample.acceleration_m_s2 == pytest.approx(
            (later.velocity_m_s - earlier.velocity_m_s) / (2 * h), rel=1e-6, abs=1e-12)
        assert sample.jerk_m_s3 == pytest.approx(
            (later.acceleration_m_s2 - earlier.acceleration_m_s2) / (2 * h), rel=1e-6, abs=1e-12)


def test_sample_extrapolation_is_exact_for_a_cubic() -> None:
    sample = ReferenceSample(0.01, -0.2, 3.0, 12.0)
    h = 0.05
    later = sample.at(h)
    assert later.height_m == pytest.approx(0.01 - 0.2 * h + 1.5 * h**2 + 2.0 * h**3)
    assert later.velocity_m_s == pytest.approx(-0.2 + 3.0 * h + 6.0 * h**2)
    assert later.acceleration_m_s2 == pytest.approx(3.0 + 12.0 * h)
    assert sample.at(0.0) is sample


def test_make_reference_builds_the_configured_kind() -> None:
    assert isinstance(make_reference(ReferenceSettings(), 0.0, 1e-3), ConstantReference)
    assert make_reference(ReferenceSettings(), 0.01, 1e-3).step(5.0, 0.3, 1.0).height_m == 0.01
    road = make_reference(ReferenceSettings(kind="road_following"), 0.0, 1e-3)
    assert isinstance(road, RoadFollowingReference)
    assert isinstance(make_reference(ReferenceSettings(kind="sine"), 0.0, 1e-3), SineReference)


@pytest.mark.parametrize(
    "changes",
    [{"kind": "ramp"}, {"cutoff_hz": 0.0}, {"damping": -1.0}, {"sine_frequency_hz": -1.0},
     {"sine_amplitude_m": math.nan}],
)
def test_reference_settings_reject_bad_values(changes: dict) -> None:
    with pytest.raises(ValueError):
        ReferenceSettings(**changes)


@pytest.mark.parametrize("damping", [0.3, 0.7, 1.0, 1.0 + 1e-9, 1.5])
@pytest.mark.parametrize(("cutoff_hz", "period_s"), [(0.5, 1e-3), (1.2, 5e-3), (3.0, 2e-3)])
def test_closed_form_zoh_equals_scipy_cont2discrete(
    cutoff_hz: float, period_s: float, damping: float
) -> None:
    from scipy.signal import cont2discrete

    from pneusus_hil.control.reference import zoh_second_order

    omega = 2.0 * math.pi * cutoff_hz
    a = np.array([[0.0, 1.0], [-omega * omega, -2.0 * damping * omega]])
    b = np.array([[0.0], [omega * omega]])
    ad, bd, *_ = cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), period_s, method="zoh")
    transition, input_vector = zoh_second_order(cutoff_hz, damping, period_s)
    assert np.allclose(transition, ad, rtol=0.0, atol=1e-12)
    assert np.allclose(input_vector, bd[:, 0], rtol=0.0, atol=1e-12)
