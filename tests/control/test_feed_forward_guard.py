"""proposed_road's feed-forward guard (``[controller.proposed_road]
feed_forward_guard_rho_inf``, default 2, 0 = off): beyond that many rho_inf from its reference
and moving away from it, the x5 command's own rate may cancel the x5 feedback, not reverse it;
it gives way where that feedback would push the suspension further towards a stop it is near
(``feed_forward_guard_travel_m``, default 2.5 cm)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.proposed import (
    FEED_FORWARD_GUARD_SPEED_M_S,
    FEED_FORWARD_GUARD_TRAVEL_WIDTH_M,
    guarded_known_terms,
)
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.suite.definition import load_suite

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
START_M, WIDTH_M = 0.02, 0.01  # 2 rho_inf of proposed_road's 1 cm funnel, and one more


def test_near_the_reference_or_moving_towards_it_the_known_terms_pass_unchanged() -> None:
    # inside the start, away from the reference
    assert guarded_known_terms(-40.0, 9.0, 0.015, 0.3, START_M, WIDTH_M) == -40.0
    # far from the reference but moving towards it (e1 > 0, x2 - x_d' < 0), either side
    assert guarded_known_terms(-40.0, 9.0, 0.05, -0.3, START_M, WIDTH_M) == -40.0
    assert guarded_known_terms(40.0, -9.0, -0.05, 0.3, START_M, WIDTH_M) == 40.0
    # no x5 feedback to keep
    assert guarded_known_terms(-40.0, 0.0, 0.05, 0.3, START_M, WIDTH_M) == -40.0


def test_far_and_moving_away_the_known_terms_cancel_the_feedback_but_never_reverse_it() -> None:
    # the body 5 cm above its reference and rising away from it at 0.3 m/s: fully guarded
    assert guarded_known_terms(-40.0, 9.0, 0.05, 0.3, START_M, WIDTH_M) == -9.0
    assert guarded_known_terms(40.0, -9.0, -0.05, -0.3, START_M, WIDTH_M) == 9.0
    # known terms that push the same way as the feedback, or less than it, are left alone
    assert guarded_known_terms(5.0, 9.0, 0.05, 0.3, START_M, WIDTH_M) == 5.0
    assert guarded_known_terms(-4.0, 9.0, 0.05, 0.3, START_M, WIDTH_M) == -4.0


def test_the_guard_grows_continuously_with_the_distance_and_the_speed() -> None:
    known, feedback = -40.0, 9.0
    half_out = START_M + 0.5 * WIDTH_M
    quarter_speed = 0.25 * FEED_FORWARD_GUARD_SPEED_M_S
    share = 0.5 * 0.25
    expected = known + share * (-feedback - known)
    assert guarded_known_terms(known, feedback, half_out, quarter_speed, START_M, WIDTH_M) == (
        pytest.approx(expected, rel=1e-12))
    # at the start and at zero relative speed the guard has no effect yet
    assert guarded_known_terms(known, feedback, START_M + 1e-12, 0.3, START_M, WIDTH_M) == (
        pytest.approx(known, rel=1e-9))
    assert guarded_known_terms(known, feedback, 0.05, 1e-12, START_M, WIDTH_M) == (
        pytest.approx(known, rel=1e-9))


@given(
    known=st.floats(-1e4, 1e4), feedback=st.floats(-1e3, 1e3),
    error_m=st.floats(-0.2, 0.2), relative_velocity_m_s=st.floats(-2.0, 2.0),
)
def test_fully_guarded_the_sum_never_has_the_opposite_sign_of_the_feedback(
    known: float, feedback: float, error_m: float, relative_velocity_m_s: float,
) -> None:
    guarded = guarded_known_terms(known, feedback, error_m, relative_velocity_m_s,
                                  START_M, WIDTH_M)
    far_and_away = (abs(error_m) >= START_M + WIDTH_M
                    and error_m * relative_velocity_m_s > 0.0
                    and abs(relative_velocity_m_s) >= FEED_FORWARD_GUARD_SPEED_M_S)
    if far_and_away:
        assert (feedback + guarded) * feedback >= 0.0
    # never beyond the clamp: between the law's known terms and the limit -feedback
    assert min(known, -feedback) - 1e-9 <= guarded <= max(known, -feedback) + 1e-9


def test_near_a_stop_the_guard_gives_way_where_the_feedback_pushes_into_it() -> None:
    known, feedback, travel_m = -40.0, 9.0, 0.025
    # the body 5 cm above its reference and rising: the feedback lowers it, compressing the
    # suspension; at 3 cm of compression (the middle of the give-way) the guard acts by half
    middle_m = -(travel_m + 0.5 * FEED_FORWARD_GUARD_TRAVEL_WIDTH_M)
    assert guarded_known_terms(known, feedback, 0.05, 0.3, START_M, WIDTH_M,
                               middle_m, travel_m) == pytest.approx(0.5 * (known - feedback))
    # beyond the give-way the law's own known terms pass, as without the guard
    past_m = -(travel_m + FEED_FORWARD_GUARD_TRAVEL_WIDTH_M + 1e-6)
    assert guarded_known_terms(known, feedback, 0.05, 0.3, START_M, WIDTH_M,
                               past_m, travel_m) == known
    # the same deflection the other way (extended, the feedback compresses away from the rebound
    # stop), or a smaller one: fully guarded
    assert guarded_known_terms(known, feedback, 0.05, 0.3, START_M, WIDTH_M,
                               -past_m, travel_m) == -feedback
    assert guarded_known_terms(known, feedback, 0.05, 0.3, START_M, WIDTH_M,
                               -travel_m, travel_m) == -feedback
    # a body below its reference and falling: the feedback lifts it, extending the suspension
    assert guarded_known_terms(-known, -feedback, -0.05, -0.3, START_M, WIDTH_M,
                               -past_m, travel_m) == -known
    assert guarded_known_terms(-known, -feedback, -0.05, -0.3, START_M, WIDTH_M,
                               past_m, travel_m) == feedback


def test_the_guard_is_on_by_default_validated_and_only_proposed_roads() -> None:
    road = ControllerParameters().proposed_road
    assert (road.feed_forward_guard_rho_inf, road.feed_forward_guard_travel_m) == (2.0, 0.025)
    with pytest.raises(ConfigError, match="feed_forward_guard_rho_inf"):
        ControllerParameters.from_table({"proposed_road": {"feed_forward_guard_rho_inf": -1.0}})
    with pytest.raises(ConfigError, match="feed_forward_guard_travel_m"):
        ControllerParameters.from_table({"proposed_road": {"feed_forward_guard_travel_m": 2.0}})
    unguarded = ControllerParameters.from_table(
        {"proposed_road": {"feed_forward_guard_rho_inf": 0.0}})
    # the paper's law ignores proposed_road's table; far from the reference and moving away,
    # proposed_road's command changes with the guard
    measurements = [Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0)] + [
        Measurement(0.004 * k, 0.4, 0.07, 0.0, -2e3 * k, 550.0) for k in range(1, 40)]
    for name, changes in (("proposed", False), ("proposed_road", True)):
        commands = []
        for parameters in (unguarded, ControllerParameters()):
            controller = make_controller(name, parameters, 500.0)
            commands.append([controller.step(0.002 * k, m).valve_voltage_v
                             for k, m in enumerate(measurements)])
        assert (commands[0] != commands[1]) == changes, name


def _wk_m_s2(suite: str, road: str, runs: dict[str, tuple[str, float, float]]) -> dict:
    """Wk RMS (m/s^2) of named runs (controller, guard widths, guard travel m), 500 Hz."""
    case = next(c for c in load_suite(SCENARIOS / suite).cases if c.name == road)
    scenario = case.scenario()
    wk = {}
    for label, (name, widths, travel_m) in runs.items():
        settings = dataclasses.replace(scenario.controller.proposed_road,
                                       feed_forward_guard_rho_inf=widths,
                                       feed_forward_guard_travel_m=travel_m)
        parameters = dataclasses.replace(scenario.controller, proposed_road=settings)
        result = run_closed_loop(scenario, make_controller(name, parameters, 500.0), 500.0)
        assert result.divergence_time_s is None
        kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
        wk[label] = kpis["rms_acceleration_iso_wk_m_s2"]
    return wk


@pytest.mark.slow
def test_the_guard_takes_the_physical_table_top_hump_below_passive() -> None:
    """The 7 cm table-top hump at 8 m/s on the physical corner (full state, 500 Hz): without the
    guard the law re-fills the bellow it has just vented while the body overshoots the plateau
    (the x5 command's rate reverses the valve), holds the body up and meets the rebound stop as
    the wheel drops off: +54.6 % Wk against passive; with the default guard -2.1 %."""
    wk = _wk_m_s2("suite-robustness-physical.toml", "table-hump-7cm-4m-8ms", {
        "passive": ("passive", 0.0, 0.025),
        "off": ("proposed_road", 0.0, 0.025),
        "default": ("proposed_road", 2.0, 0.025),
    })
    assert wk["off"] > 1.4 * wk["passive"]
    assert wk["default"] < wk["passive"]


@pytest.mark.slow
def test_near_the_stops_the_guard_gives_way_on_the_physical_long_wave() -> None:
    """The physical corner's 0.3 Hz sine of 13 cm: the wheel drops faster than the reference
    follows, the suspension rides on its rebound stop with the body below its reference, and a
    guard that holds the feedback's direction there fills the bellow against the stop: +35 %
    Wk against the law without it. Giving way from 2.5 cm of travel keeps the law's own ride
    (within 1 %)."""
    wk = _wk_m_s2("suite-long-waves-physical.toml", "sine-0.3hz-13cm", {
        "off": ("proposed_road", 0.0, 0.025),
        "no give-way": ("proposed_road", 2.0, 1.0),
        "default": ("proposed_road", 2.0, 0.025),
    })
    assert wk["no give-way"] > 1.25 * wk["off"]
    assert wk["default"] < 1.01 * wk["off"]
