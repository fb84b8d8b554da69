"""Unit tests of the controller building blocks: Levant filter, PPF, Nussbaum, RBF, saturation."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pneusus_hil.control.levant import LevantDifferentiator
from pneusus_hil.control.nussbaum import nussbaum_gain, nussbaum_integral
from pneusus_hil.control.ppf import PerformanceFunction
from pneusus_hil.control.rbf import GaussianLayer
from pneusus_hil.control.saturation import is_saturated, saturate, smooth_saturation

# --- Levant differentiator -------------------------------------------------------------------


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 200.0])
def test_implicit_levant_recovers_the_derivative_of_a_sine(rate_hz: float) -> None:
    period_s = 1.0 / rate_hz
    amplitude, omega = 0.5, 2.0 * math.pi * 1.0  # derivative bound 3.1, second derivative 19.7
    differentiator = LevantDifferentiator(r1=126.0, r2=100.0, period_s=period_s)
    errors = []
    for index in range(int(4.0 * rate_hz)):
        t_s = index * period_s
        value, derivative = differentiator.step(amplitude * math.sin(omega * t_s))
        if t_s > 1.0:  # after the finite-time convergence
            errors.append(derivative - amplitude * omega * math.cos(omega * t_s))
            assert abs(value - amplitude * math.sin(omega * t_s)) < 2e-3
    rms_error = math.sqrt(sum(e * e for e in errors) / len(errors))
    assert rms_error < 0.03 * amplitude * omega


def test_implicit_levant_is_exact_on_a_ramp_and_does_not_chatter() -> None:
    differentiator = LevantDifferentiator(r1=126.0, r2=100.0, period_s=1e-3)
    derivatives = [differentiator.step(0.2 * k * 1e-3)[1] for k in range(3000)]
    tail = np.asarray(derivatives[-500:])
    assert np.max(np.abs(tail - 0.2)) < 1e-9


def test_explicit_levant_chatters_where_the_implicit_one_does_not() -> None:
    """On a ramp, forward Euler makes the derivative jump by about R2 dt every step."""
    period_s = 5e-3
    explicit = LevantDifferentiator(r1=40.0, r2=100.0, period_s=period_s, implicit=False)
    implicit = LevantDifferentiator(r1=40.0, r2=100.0, period_s=period_s, implicit=True)
    outputs: dict[bool, list[float]] = {True: [], False: []}
    for differentiator in (explicit, implicit):
        for k in range(2000):
            outputs[differentiator.implicit].append(differentiator.step(0.3 * k * period_s)[1])
    explicit_jumps = np.abs(np.diff(outputs[False][-200:]))
    implicit_jumps = np.abs(np.diff(outputs[True][-200:]))
    assert np.max(implicit_jumps) < 1e-9
    assert np.max(explicit_jumps) > 0.5 * 100.0 * period_s


def test_levant_rejects_non_positive_gains() -> None:
    with pytest.raises(ValueError, match="positive"):
        LevantDifferentiator(r1=0.0, r2=100.0, period_s=1e-3)


def test_levant_reset_restarts_on_the_next_input() -> None:
    differentiator = LevantDifferentiator(r1=126.0, r2=100.0, period_s=1e-3)
    for k in range(100):
        differentiator.step(float(k))
    differentiator.reset()
    assert differentiator.step(5.0) == (5.0, 0.0)


# --- prescribed performance function ---------------------------------------------------------

PAPER_FUNNEL = PerformanceFunction()


def test_funnel_starts_at_rho_0_and_decays_to_rho_inf() -> None:
    assert PAPER_FUNNEL.rho_m(0.0) == pytest.approx(0.058)
    assert PAPER_FUNNEL.rho_m(50.0) == pytest.approx(0.0029, rel=1e-9)
    times = np.linspace(0.0, 5.0, 101)
    values = [PAPER_FUNNEL.rho_m(t) for t in times]
    assert all(a > b for a, b in pairwise(values))
    h = 1e-6
    numeric = (PAPER_FUNNEL.rho_m(0.7 + h) - PAPER_FUNNEL.rho_m(0.7 - h)) / (2 * h)
    assert PAPER_FUNNEL.rho_rate_m_s(0.7) == pytest.approx(numeric, rel=1e-6)


@given(st.floats(min_value=-0.979, max_value=0.979))
def test_transform_and_inverse_round_trip(beta: float) -> None:
    z1 = PAPER_FUNNEL.transform(beta)
    assert PAPER_FUNNEL.inverse(z1) == pytest.approx(beta, abs=1e-12)


@given(st.floats(min_value=-40.0, max_value=40.0))
def test_inverse_transform_keeps_the_error_inside_the_funnel(z1: float) -> None:
    beta = PAPER_FUNNEL.inverse(z1)
    assert -PAPER_FUNNEL.kappa_lower <= beta <= PAPER_FUNNEL.kappa_upper
    for t_s in (0.0, 1.0, 10.0):
        error_m = beta * PAPER_FUNNEL.rho_m(t_s)
        assert PAPER_FUNNEL.lower_m(t_s) <= error_m <= PAPER_FUNNEL.upper_m(t_s)


def test_transform_gain_is_the_derivative_of_z1_with_respect_to_e1() -> None:
    rho = PAPER_FUNNEL.rho_m(0.3)
    for beta in (-0.9, -0.2, 0.0, 0.5, 0.95):
        h = 1e-7
        numeric = (PAPER_FUNNEL.transform(beta + h) - PAPER_FUNNEL.transform(beta - h)) / (
            2 * h * rho
        )
        assert PAPER_FUNNEL.transform_gain(beta, rho) == pytest.approx(numeric, rel=1e-5)


def test_asymmetric_funnel_transform_is_zero_where_the_error_is_centred() -> None:
    funnel = PerformanceFunction(kappa_lower=0.5, kappa_upper=1.0)
    assert funnel.transform(0.25) == pytest.approx(0.0, abs=1e-15)
    assert funnel.inverse(0.0) == pytest.approx(0.25)


def test_clamp_beta_reports_a_touch_of_the_funnel_edge() -> None:
    assert PAPER_FUNNEL.clamp_beta(0.5) == (0.5, False)
    clamped, touched = PAPER_FUNNEL.clamp_beta(1.2)
    assert touched and clamped < PAPER_FUNNEL.kappa_upper
    assert math.isfinite(PAPER_FUNNEL.transform(clamped))


def test_funnel_rejects_rho_inf_above_rho_0() -> None:
    with pytest.raises(ValueError, match="rho_0_m > rho_inf_m"):
        PerformanceFunction(rho_0_m=0.001, rho_inf_m=0.01)


# --- Nussbaum function -----------------------------------------------------------------------


def test_nussbaum_lobes_alternate_in_sign_and_grow() -> None:
    """Lemma 2: sign changes at pi/2 + k pi, lobe peaks grow like zeta^2."""
    peaks = []
    for k in range(8):
        left, right = math.pi / 2 + k * math.pi, math.pi / 2 + (k + 1) * math.pi
        samples = [nussbaum_gain(z) for z in np.linspace(left + 1e-6, right - 1e-6, 400)]
        sign = math.copysign(1.0, samples[len(samples) // 2])
        assert all(math.copysign(1.0, s) == sign for s in samples)
        assert sign == (-1.0 if k % 2 == 0 else 1.0)  # (pi/2, 3pi/2) is negative
        peaks.append(max(abs(s) for s in samples))
    assert all(b > a for a, b in pairwise(peaks))


def test_nussbaum_running_mean_reaches_new_highs_and_lows() -> None:
    """lim sup (1/s) int_0^s N = +inf and lim inf = -inf (checked on growing lobes)."""
    means = [nussbaum_integral(s) / s for s in np.linspace(1.0, 200.0, 20001)]
    first_half, second_half = means[:10000], means[10000:]
    assert max(second_half) > 2 * max(first_half) > 0
    assert min(second_half) < 2 * min(first_half) < 0


def test_nussbaum_integral_matches_numerical_quadrature() -> None:
    grid = np.linspace(0.0, 7.0, 70001)
    numeric = np.trapezoid([nussbaum_gain(z) for z in grid], grid)
    assert nussbaum_integral(7.0) == pytest.approx(numeric, rel=1e-6)


def test_default_initial_zeta_is_in_the_stabilising_lobe() -> None:
    assert nussbaum_gain(2.0) == pytest.approx(-1.6646, abs=1e-4)


# --- RBF layer -------------------------------------------------------------------------------


def test_rbf_activations_are_bounded_in_zero_one_and_peak_at_centres() -> None:
    layer = GaussianLayer((-0.06, -0.6, -15.0), (0.06, 0.6, 15.0), node_count=20)
    rng = np.random.default_rng(3)
    for point in rng.uniform(-100.0, 100.0, size=(200, 3)):
        activations = layer.activations(tuple(point))
        assert all(0.0 <= a <= 1.0 for a in activations)
        assert 0.0 <= layer.energy(tuple(point)) <= layer.node_count
    for index, centre in enumerate(layer.centres):
        assert layer.activations(centre)[index] == pytest.approx(1.0)
    assert 1.0 <= layer.maximum_energy <= layer.node_count


def test_rbf_centres_lie_in_the_box_and_are_distinct() -> None:
    layer = GaussianLayer((-1.0, 0.0), (1.0, 5.0), node_count=20)
    centres = np.asarray(layer.centres)
    assert centres.shape == (20, 2)
    assert np.all(centres[:, 0] >= -1.0) and np.all(centres[:, 0] <= 1.0)
    assert np.all(centres[:, 1] >= 0.0) and np.all(centres[:, 1] <= 5.0)
    assert len({tuple(c) for c in layer.centres}) == 20


def test_rbf_vectorised_form_matches_the_scalar_one() -> None:
    layer = GaussianLayer((-1.0, -2.0), (1.0, 2.0), node_count=7)
    points = np.array([[0.1, 0.2], [-0.9, 1.9], [5.0, -5.0]])
    batch = layer.activation_array(points)
    for row, point in zip(batch, points, strict=True):
        assert row == pytest.approx(layer.activations(tuple(point)))


# --- saturation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "expected"),
    [(0.0, 0.0), (9.999, 9.999), (10.0, 10.0), (10.0001, 10.0), (-10.0, -10.0), (-1e9, -10.0)],
)
def test_saturation_is_exact_at_and_around_the_bounds(value: float, expected: float) -> None:
    assert saturate(value, 10.0) == expected


def test_saturation_of_non_finite_values() -> None:
    assert saturate(float("nan"), 10.0) == 0.0
    assert saturate(float("inf"), 10.0) == 10.0
    assert saturate(float("-inf"), 10.0) == -10.0


def test_is_saturated_at_the_bound() -> None:
    assert is_saturated(10.0, 10.0) and is_saturated(-10.5, 10.0)
    assert not is_saturated(9.9999, 10.0)


@given(st.floats(min_value=-1e6, max_value=1e6))
def test_smooth_saturation_stays_inside_and_has_unit_slope_at_zero(value: float) -> None:
    assert abs(smooth_saturation(value, 10.0)) <= 10.0
    h = 1e-6
    slope = (smooth_saturation(h, 10.0) - smooth_saturation(-h, 10.0)) / (2 * h)
    assert slope == pytest.approx(1.0, rel=1e-6)
