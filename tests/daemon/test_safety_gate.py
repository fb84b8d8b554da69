"""Transmit safety gate: dense around every limit, plus property tests.

Exact binary values are used at the limits (dt = 1/512 s, rate 5000 V/s: 9.765625 V per
period) so that "at the limit" is exact and "just outside" is one ulp away.
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneusus_hil.daemon.safety_gate import (
    DEFAULT_RATE_LIMIT_V_S,
    DEFAULT_VOLTAGE_LIMIT_V,
    GateCounts,
    GateResult,
    SafetyGate,
    SafetyGateSettings,
)

DT_S = 1.0 / 512.0
STEP_V = DEFAULT_RATE_LIMIT_V_S * DT_S  # 9.765625, exact
LONG_DT_S = 1.0  # 5000 V allowed: the rate limit never acts
LIMIT_V = DEFAULT_VOLTAGE_LIMIT_V
UP = math.inf
DOWN = -math.inf


def _positive(value: float) -> bool:
    return math.copysign(1.0, value) > 0.0


def test_defaults_are_the_documented_ones() -> None:
    assert (DEFAULT_VOLTAGE_LIMIT_V, DEFAULT_RATE_LIMIT_V_S) == (10.0, 5000.0)
    assert STEP_V == 9.765625


# --- clamp ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("request_v", "expected_v", "clamped"),
    [
        (0.0, 0.0, False),
        (1.0, 1.0, False),
        (math.nextafter(LIMIT_V, 0.0), math.nextafter(LIMIT_V, 0.0), False),  # just inside
        (LIMIT_V, LIMIT_V, False),  # at
        (math.nextafter(LIMIT_V, UP), LIMIT_V, True),  # just outside
        (10.5, LIMIT_V, True),
        (1e308, LIMIT_V, True),
        (sys.float_info.max, LIMIT_V, True),
        (math.nextafter(-LIMIT_V, 0.0), math.nextafter(-LIMIT_V, 0.0), False),
        (-LIMIT_V, -LIMIT_V, False),
        (math.nextafter(-LIMIT_V, DOWN), -LIMIT_V, True),
        (-1e308, -LIMIT_V, True),
        (-sys.float_info.max, -LIMIT_V, True),
        (5e-324, 5e-324, False),  # smallest subnormal
        (-5e-324, -5e-324, False),
        (sys.float_info.min, sys.float_info.min, False),  # smallest normal
        (10, 10.0, False),  # an int
        (11, LIMIT_V, True),
        (np.float64(-12.0), -LIMIT_V, True),
        (Fraction(1, 4), 0.25, False),
    ],
)
def test_clamp_at_and_around_the_voltage_limit(
    request_v: float, expected_v: float, clamped: bool
) -> None:
    gate = SafetyGate()
    result = gate.step(request_v, LONG_DT_S, True)
    assert result == GateResult(expected_v, clamped=clamped)
    assert type(result.voltage_v) is float
    assert gate.counts.clamped == int(clamped)


@pytest.mark.parametrize("zero", [0.0, -0.0])
def test_zero_request_of_either_sign_sends_positive_zero(zero: float) -> None:
    result = SafetyGate().step(zero, DT_S, True)
    assert result == GateResult(0.0)
    assert _positive(result.voltage_v)


def test_rate_limited_move_to_negative_zero_sends_positive_zero() -> None:
    gate = SafetyGate()
    gate.step(STEP_V, DT_S, True)
    result = gate.step(-0.0, DT_S, True)  # exactly one step back, lands on -0.0 or 0.0
    assert result.voltage_v == 0.0 and _positive(result.voltage_v)
    assert not result.rate_limited


def test_custom_voltage_limit() -> None:
    gate = SafetyGate(SafetyGateSettings(voltage_limit_v=5.0))
    assert gate.step(5.0, LONG_DT_S, True) == GateResult(5.0)
    assert gate.step(math.nextafter(5.0, UP), LONG_DT_S, True) == GateResult(5.0, clamped=True)
    assert gate.step(-7.0, LONG_DT_S, True) == GateResult(-5.0, clamped=True)


# --- non-finite and non-numbers ----------------------------------------------------------


@pytest.mark.parametrize(
    "bad", [math.nan, -math.nan, math.inf, -math.inf, np.float64("nan"), 10**400, -(10**400),
            None, "5", True, False, [1.0], complex(1.0, 0.0)]
)
def test_non_finite_or_non_number_request_sends_zero(bad: object) -> None:
    gate = SafetyGate()
    result = gate.step(bad, DT_S, True)  # type: ignore[arg-type]
    assert result == GateResult(0.0, non_finite=True)
    assert _positive(result.voltage_v)
    assert gate.counts == GateCounts(non_finite=1)


def test_non_finite_request_resets_the_rate_limiter_memory_to_zero() -> None:
    gate = SafetyGate()
    gate.step(LIMIT_V, DT_S, True)
    assert gate.step(LIMIT_V, DT_S, True).voltage_v == LIMIT_V  # two steps to the limit
    assert gate.step(math.nan, DT_S, True).voltage_v == 0.0  # immediately 0 V, not a ramp
    assert gate.previous_voltage_v == 0.0
    after = gate.step(LIMIT_V, DT_S, True)  # ramps up again from 0 V: memory is 0, not NaN
    assert after == GateResult(STEP_V, rate_limited=True)
    assert math.isfinite(gate.previous_voltage_v)


def test_nan_never_poisons_later_outputs() -> None:
    gate = SafetyGate()
    outputs = [gate.step(value, DT_S, True).voltage_v for value in (5.0, math.nan, 5.0, 5.0)]
    assert outputs == [5.0, 0.0, 5.0, 5.0]


# --- rate limit --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("request_v", "expected_v", "rate_limited"),
    [
        (math.nextafter(STEP_V, 0.0), math.nextafter(STEP_V, 0.0), False),  # just inside
        (STEP_V, STEP_V, False),  # at
        (math.nextafter(STEP_V, UP), STEP_V, True),  # just outside
        (LIMIT_V, STEP_V, True),
        (-STEP_V, -STEP_V, False),
        (math.nextafter(-STEP_V, DOWN), -STEP_V, True),
        (-LIMIT_V, -STEP_V, True),
    ],
)
def test_rate_limit_at_and_around_the_step_from_zero(
    request_v: float, expected_v: float, rate_limited: bool
) -> None:
    gate = SafetyGate()
    result = gate.step(request_v, DT_S, True)
    assert result == GateResult(expected_v, rate_limited=rate_limited)
    assert gate.counts.rate_limited == int(rate_limited)


def test_rate_limit_from_a_nonzero_previous_output() -> None:
    gate = SafetyGate()
    gate.step(-4.0, DT_S, True)
    assert gate.step(-4.0 + STEP_V, DT_S, True) == GateResult(5.765625)  # at, upwards
    assert gate.step(-LIMIT_V, DT_S, True) == GateResult(-4.0, rate_limited=True)
    assert gate.step(-4.0 - STEP_V, DT_S, True) == GateResult(-LIMIT_V, clamped=True)


def test_clamped_and_rate_limited_together() -> None:
    gate = SafetyGate()
    gate.step(-5.0, DT_S, True)
    result = gate.step(20.0, DT_S, True)
    assert result == GateResult(-5.0 + STEP_V, clamped=True, rate_limited=True)
    assert gate.counts == GateCounts(clamped=1, rate_limited=1)


def test_clamped_but_within_the_step_is_not_rate_limited() -> None:
    gate = SafetyGate()
    gate.step(5.0, DT_S, True)
    assert gate.step(15.0, DT_S, True) == GateResult(LIMIT_V, clamped=True)


def test_custom_rate_limit() -> None:
    gate = SafetyGate(SafetyGateSettings(rate_limit_v_s=512.0))
    assert gate.step(5.0, DT_S, True) == GateResult(1.0, rate_limited=True)
    assert gate.step(5.0, DT_S, True) == GateResult(2.0, rate_limited=True)
    assert gate.step(2.5, DT_S, True) == GateResult(2.5)


# --- sample period edge cases ------------------------------------------------------------


@pytest.mark.parametrize("zero_dt", [0.0, -0.0])
def test_zero_period_holds_the_previous_output(zero_dt: float) -> None:
    gate = SafetyGate()
    gate.step(3.0, DT_S, True)
    assert gate.step(3.0, zero_dt, True) == GateResult(3.0)
    assert gate.step(7.0, zero_dt, True) == GateResult(3.0, rate_limited=True)
    assert gate.step(20.0, zero_dt, True) == GateResult(3.0, clamped=True, rate_limited=True)


def test_subnormal_period_allows_a_subnormal_step() -> None:
    gate = SafetyGate()
    result = gate.step(1.0, 5e-324, True)
    assert result == GateResult(DEFAULT_RATE_LIMIT_V_S * 5e-324, rate_limited=True)
    assert 0.0 < result.voltage_v < 1e-300


@pytest.mark.parametrize("huge_dt", [1e300, sys.float_info.max])
def test_huge_period_lifts_the_rate_limit_but_not_the_clamp(huge_dt: float) -> None:
    gate = SafetyGate()
    assert gate.step(-LIMIT_V, huge_dt, True) == GateResult(-LIMIT_V)
    assert gate.step(50.0, huge_dt, True) == GateResult(LIMIT_V, clamped=True)


@pytest.mark.parametrize("bad_dt", [math.nan, math.inf, -math.inf, -5e-324, -DT_S, -1e308])
def test_invalid_period_sends_zero(bad_dt: float) -> None:
    gate = SafetyGate()
    gate.step(5.0, DT_S, True)
    result = gate.step(5.0, bad_dt, True)
    assert result == GateResult(0.0, invalid_period=True)
    assert gate.previous_voltage_v == 0.0
    assert gate.counts == GateCounts(invalid_period=1)


# --- engage gate and counts --------------------------------------------------------------


@pytest.mark.parametrize("request_v", [0.0, 5.0, -LIMIT_V, 1e308, math.nan, math.inf])
@pytest.mark.parametrize("dt_s", [DT_S, 0.0, math.nan, -1.0])
def test_not_engaged_always_sends_positive_zero_without_inspecting(
    request_v: float, dt_s: float
) -> None:
    gate = SafetyGate()
    result = gate.step(request_v, dt_s, False)
    assert result == GateResult(0.0)
    assert _positive(result.voltage_v)
    assert gate.counts == GateCounts(disengaged=1)


def test_disengaging_drops_to_zero_at_once_and_reengaging_ramps_from_zero() -> None:
    gate = SafetyGate()
    gate.step(LIMIT_V, DT_S, True)
    gate.step(LIMIT_V, DT_S, True)
    assert gate.step(LIMIT_V, DT_S, False).voltage_v == 0.0
    assert gate.step(LIMIT_V, DT_S, True) == GateResult(STEP_V, rate_limited=True)


def test_counts_and_reset() -> None:
    gate = SafetyGate()
    script = [
        (20.0, LONG_DT_S, True),  # clamped
        (-20.0, DT_S, True),  # clamped and rate limited
        (math.nan, DT_S, True),  # non-finite
        (1.0, math.nan, True),  # invalid period
        (1.0, DT_S, False),  # disengaged
        (1.0, DT_S, False),  # disengaged
        (1.0, DT_S, True),  # nothing
    ]
    for request_v, dt_s, engaged in script:
        gate.step(request_v, dt_s, engaged)
    assert gate.counts == GateCounts(
        clamped=2, rate_limited=1, non_finite=1, invalid_period=1, disengaged=2
    )
    assert gate.previous_voltage_v == 1.0
    gate.reset()
    assert gate.counts == GateCounts()
    assert gate.previous_voltage_v == 0.0


@pytest.mark.parametrize(
    "arguments",
    [
        {"voltage_limit_v": 0.0},
        {"voltage_limit_v": -1.0},
        {"voltage_limit_v": math.nan},
        {"voltage_limit_v": math.inf},
        {"voltage_limit_v": True},
        {"voltage_limit_v": "10"},
        {"rate_limit_v_s": 0.0},
        {"rate_limit_v_s": -0.0},
        {"rate_limit_v_s": -5000.0},
        {"rate_limit_v_s": math.inf},
        {"rate_limit_v_s": math.nan},
    ],
)
def test_settings_reject_bad_limits(arguments: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=next(iter(arguments))):
        SafetyGateSettings(**arguments)  # type: ignore[arg-type]


def test_settings_accept_tiny_positive_limits() -> None:
    gate = SafetyGate(SafetyGateSettings(voltage_limit_v=5e-324, rate_limit_v_s=5e-324))
    assert gate.step(1.0, 1.0, True) == GateResult(5e-324, clamped=True)


# --- properties --------------------------------------------------------------------------

_REQUESTS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-12.0, 12.0),
    st.integers(-(10**400), 10**400),
    st.sampled_from([LIMIT_V, -LIMIT_V, 0.0, -0.0, 5e-324]),
)
_PERIODS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([DT_S, 1e-3, 2e-3, 5e-3, 0.0, -0.0, 5e-324]),
)
_SETTINGS = st.builds(
    SafetyGateSettings,
    voltage_limit_v=st.floats(1e-3, 10.0),
    rate_limit_v_s=st.floats(1.0, 1e6),
)


@settings(max_examples=300, deadline=None)
@given(
    _SETTINGS,
    st.lists(st.tuples(_REQUESTS, _PERIODS, st.booleans()), min_size=1, max_size=40),
)
def test_output_is_always_finite_bounded_and_rate_limited(
    gate_settings: SafetyGateSettings, steps: list[tuple[float, float, bool]]
) -> None:
    gate = SafetyGate(gate_settings)
    limit_v = gate_settings.voltage_limit_v
    for request_v, dt_s, engaged in steps:
        previous_v = gate.previous_voltage_v
        result = gate.step(request_v, dt_s, engaged)
        voltage_v = result.voltage_v
        assert type(voltage_v) is float and math.isfinite(voltage_v)
        assert -limit_v <= voltage_v <= limit_v
        assert voltage_v != 0.0 or _positive(voltage_v)
        assert gate.previous_voltage_v == voltage_v
        period_ok = isinstance(dt_s, float) and math.isfinite(dt_s) and dt_s >= 0.0
        if not (engaged and period_ok) or result.non_finite:
            assert voltage_v == 0.0
            continue
        step_v = gate_settings.rate_limit_v_s * dt_s
        if math.isfinite(step_v):  # an infinite step (huge dt) bounds nothing
            # The bound in exact arithmetic, up to the rounding of previous +- step.
            tolerance_v = 2.0 * math.ulp(max(abs(previous_v), step_v, abs(voltage_v)))
            change_v = abs(Fraction(voltage_v) - Fraction(previous_v))
            assert change_v <= Fraction(step_v) + Fraction(tolerance_v)
        target_v = min(max(float(request_v), -limit_v), limit_v)
        # Never overshoots: the output lies between the previous output and the target.
        assert min(previous_v, target_v) <= voltage_v <= max(previous_v, target_v)
        assert result.rate_limited == (voltage_v != target_v)
        assert result.clamped == (target_v != float(request_v))


@settings(max_examples=100, deadline=None)
@given(st.floats(-10.0, 10.0), st.floats(20.0 / DEFAULT_RATE_LIMIT_V_S, 1.0))
def test_requests_within_the_limits_pass_unchanged_when_the_step_allows(
    request_v: float, dt_s: float
) -> None:
    """A period of at least 4 ms allows the full 20 V swing: the gate must not touch it."""
    gate = SafetyGate()
    gate.step(-math.copysign(LIMIT_V, request_v), 1.0, True)  # start at the opposite limit
    assert gate.step(request_v, dt_s, True) == GateResult(request_v + 0.0)


@pytest.mark.parametrize(
    ("previous_v", "request_v", "expected_v", "clamped", "rate_limited"),
    [
        (4.0, 4.0 - STEP_V, -5.765625, False, False),  # at the step, downwards
        (4.0, math.nextafter(4.0 - STEP_V, DOWN), -5.765625, False, True),  # one ulp beyond
        (-4.0, math.nextafter(-4.0 + STEP_V, UP), 5.765625, False, True),  # one ulp beyond, up
        (9.0, LIMIT_V, LIMIT_V, False, False),  # at the limit within the step
        (9.0, math.nextafter(LIMIT_V, UP), LIMIT_V, True, False),  # one ulp beyond the limit
        (-9.0, math.nextafter(-LIMIT_V, DOWN), -LIMIT_V, True, False),
        (LIMIT_V, -LIMIT_V, LIMIT_V - STEP_V, False, True),  # full swing, one step per period
    ],
)
def test_rate_limit_and_clamp_from_a_nonzero_previous_output_one_ulp_around(
    previous_v: float, request_v: float, expected_v: float, clamped: bool, rate_limited: bool
) -> None:
    gate = SafetyGate()
    gate.step(previous_v, LONG_DT_S, True)
    assert gate.previous_voltage_v == previous_v
    result = gate.step(request_v, DT_S, True)
    assert result == GateResult(expected_v, clamped=clamped, rate_limited=rate_limited)
