"""The shared PPF front end: paper funnel, re-planning funnel, touch and re-plan counts."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneusus_hil.control.funnel import FunnelSettings, PpfFrontEnd
from pneusus_hil.control.ppf import PerformanceFunction

FUNNEL = PerformanceFunction()
PERIOD_S = 1e-3


def _front_end(**changes: object) -> PpfFrontEnd:
    return PpfFrontEnd(FUNNEL, FunnelSettings(**changes), PERIOD_S)


@pytest.mark.parametrize("mode", ["paper", "replanning"])
def test_an_unreplanned_front_end_is_exactly_the_papers_transform(mode: str) -> None:
    front_end = _front_end(mode=mode)
    for t_s, error_m in ((0.0, 0.05), (0.4, -0.01), (2.0, 0.001), (9.0, -0.0005)):
        point = front_end.update(t_s, error_m)
        rho = FUNNEL.rho_m(t_s)
        beta = error_m / rho
        assert point.rho_m == rho and point.rho_rate_m_s == FUNNEL.rho_rate_m_s(t_s)
        assert point.transformed_error == FUNNEL.transform(beta)
        assert point.transform_gain_1_m == FUNNEL.transform_gain(beta, rho)
        assert point.coupling_m == rho * rho * point.transform_gain_1_m * point.transformed_error
        assert point.upper_m == FUNNEL.upper_m(t_s) and point.lower_m == FUNNEL.lower_m(t_s)
        assert not point.touched
    assert front_end.funnel_replans == 0 and front_end.funnel_touches == 0


def test_the_paper_funnel_clamps_at_its_edge_and_counts_touches() -> None:
    front_end = _front_end(mode="paper")
    point = front_end.update(3.0, 0.01)  # rho(3) = 5.4 mm: far outside
    assert point.touched and front_end.funnel_touches == 1 and front_end.funnel_replans == 0
    assert point.beta == pytest.approx(FUNNEL.kappa_upper - 1e-6)
    assert point.transform_gain_1_m > 1e5  # the gain explodes at the edge


def test_replanning_restarts_the_funnel_around_the_error() -> None:
    front_end = _front_end(restart_fraction=0.9)
    t_s = 3.0
    error_m = 0.97 * FUNNEL.upper_m(t_s)  # reaches the trigger
    point = front_end.update(t_s, error_m)
    assert front_end.funnel_replans == 1 and not point.touched
    assert front_end.plan_start_s == t_s
    assert point.rho_m == pytest.approx(error_m / (0.9 * FUNNEL.kappa_upper))
    assert point.error_m / point.upper_m == pytest.approx(0.9)
    # the new plan decays at the design rate towards rho_inf
    later = front_end.evaluate(t_s + 1.0, 0.0).rho_m
    expected = (point.rho_m - FUNNEL.rho_inf_m) * math.exp(-FUNNEL.decay_rate_1_s) + (
        FUNNEL.rho_inf_m)
    assert later == pytest.approx(expected)
    # hysteresis: the same error on the next sample does not re-plan again
    front_end.update(t_s + PERIOD_S, error_m)
    assert front_end.funnel_replans == 1


def test_by_default_the_funnel_widens_continuously_with_a_growing_error() -> None:
    """Restart at the trigger: re-planned every sample, e1 at 0.97 of the bound, z1 constant."""
    front_end = _front_end()
    start_m = 0.97 * FUNNEL.upper_m(3.0)
    points = [front_end.update(3.0 + k * PERIOD_S, start_m + 1e-5 * k) for k in range(100)]
    assert front_end.funnel_replans == 100 and front_end.funnel_touches == 0
    ratios = [p.error_m / p.upper_m for p in points]
    assert ratios == pytest.approx([0.97] * 100)
    gains = [p.transform_gain_1_m * p.rho_m for p in points]
    assert max(gains) - min(gains) < 1e-9 * max(gains)  # varsigma rho continuous (constant)


def test_replanning_below_zero_uses_the_lower_bound() -> None:
    funnel = PerformanceFunction(kappa_lower=0.5, kappa_upper=1.0)
    front_end = PpfFrontEnd(funnel, FunnelSettings(restart_fraction=0.9), PERIOD_S)
    error_m = -0.97 * 0.5 * funnel.rho_m(4.0)
    point = front_end.update(4.0, error_m)
    assert front_end.funnel_replans == 1
    assert point.error_m / point.lower_m == pytest.approx(0.9)


def test_beyond_the_widest_funnel_the_error_is_limited_and_counted_as_a_touch() -> None:
    front_end = _front_end(maximum_rho_0_m=0.02)
    point = front_end.update(3.0, 0.05)
    assert front_end.funnel_replans == 1 and point.rho_m == pytest.approx(0.02)
    assert point.touched and front_end.funnel_touches == 1
    assert point.beta == pytest.approx(0.97 * FUNNEL.kappa_upper)
    assert math.isfinite(point.coupling_m) and point.transform_gain_1_m < 1e3 / point.rho_m


def test_saturation_while_the_error_grows_replans_after_the_configured_time() -> None:
    front_end = _front_end(saturation_time_s=0.05)
    t_s, error_m = 3.0, 0.5 * FUNNEL.upper_m(3.0)
    steps = round(0.05 / PERIOD_S)
    for index in range(steps):
        front_end.update(t_s + index * PERIOD_S, error_m)
        assert front_end.funnel_replans == 0
        front_end.observe_command(-12.0, 10.0, error_m, +0.01)  # saturated, |e1| grows
    front_end.update(t_s + steps * PERIOD_S, error_m)
    assert front_end.funnel_replans == 1
    assert front_end.plan_start_s == pytest.approx(t_s + steps * PERIOD_S)


@pytest.mark.parametrize(
    ("voltage_v", "error_rate_m_s"), [(-12.0, -0.01), (5.0, 0.01)],
    ids=["saturated-while-correcting", "growing-but-unsaturated"],
)
def test_no_saturation_replan_unless_saturated_while_the_error_grows(
    voltage_v: float, error_rate_m_s: float
) -> None:
    front_end = _front_end(saturation_time_s=0.01)
    for index in range(100):
        front_end.update(3.0 + index * PERIOD_S, 0.002)
        front_end.observe_command(voltage_v, 10.0, 0.002, error_rate_m_s)
    assert front_end.funnel_replans == 0


def test_reset_restores_the_designed_funnel_and_the_counts() -> None:
    front_end = _front_end()
    front_end.update(3.0, 0.05)
    front_end.reset()
    assert (front_end.plan_start_s, front_end.plan_rho_0_m) == (0.0, FUNNEL.rho_0_m)
    assert front_end.funnel_replans == 0 and front_end.funnel_touches == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.09, 0.09), min_size=1, max_size=200))
def test_the_transform_never_sees_the_error_at_its_edge(errors: list[float]) -> None:
    """Any error history within the widest funnel: e1 stays strictly inside, gains finite."""
    front_end = _front_end()
    for index, error_m in enumerate(errors):
        point = front_end.update(index * 0.01, error_m)
        assert point.lower_m < error_m < point.upper_m
        assert abs(point.beta) <= 0.97 * FUNNEL.kappa_upper + 1e-12
        assert math.isfinite(point.coupling_m) and math.isfinite(point.velocity_feedback_m_s(35))
    assert front_end.funnel_touches == 0


@pytest.mark.parametrize(
    "changes",
    [{"mode": "broken"}, {"trigger_fraction": 1.0}, {"restart_fraction": 0.98},
     {"maximum_rho_0_m": 0.0}, {"saturation_time_s": 0.0}],
)
def test_funnel_settings_reject_bad_values(changes: dict) -> None:
    with pytest.raises(ValueError):
        FunnelSettings(**changes)
