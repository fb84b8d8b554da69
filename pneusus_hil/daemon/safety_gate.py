"""Transmit safety gate: the last word on every valve command before it is encoded.

Whatever the controller or the state machine asks for, the voltage that leaves the gate is
finite, within +-``voltage_limit_v`` and never ``-0.0``. In this order, each period:

1. **Engage gate.** Not engaged: 0 V, immediately (0 V closes the valve and holds the bellow
   pressure, the safe state); the request is ignored and not inspected.
2. **Sample period guard.** ``dt_s`` NaN, infinite or negative: 0 V immediately
   (``invalid_period``); a caller that cannot tell how much time passed gets the safe value.
3. **Non-finite guard.** A NaN or +-inf request, an integer too large for a float, or not a
   real number at all (a bool, a string, None): 0 V immediately (``non_finite``).
4. **Clamp** to +-``voltage_limit_v`` (``clamped``).
5. **Rate limit.** The change from the previous output is at most ``rate_limit_v_s * dt_s``
   (``rate_limited``). ``dt_s = 0`` therefore holds the previous output.

The rate limiter's memory is the voltage actually sent, which is always finite: a NaN never
enters it (NaN would defeat every later comparison: ``min``/``max`` with NaN depend on the
argument order, and a NaN memory would make every later bound NaN). The safe value is applied
without rate limiting, and the memory becomes 0 V, so that a re-engagement ramps up from 0 V.

Default rate limit: 5000 V/s, a full 20 V swing in 4 ms, faster than a proportional valve's
spool can follow (about 10-30 ms full stroke), so the gate removes only steps the valve could
not execute anyway. Measured on the offline paper scenario (full state, 10 s, commit e4a4073),
the share of periods in which the commands change faster than that is 0 % for backstepping at
every rate, 0.02-0.04 % for CFC and PPF and 0.12 % for the proposed controller at 500 Hz (its
transient between 0.7 and 1.0 s), 0.10 % at 1000 Hz and 0 % for every controller at 200 Hz
(25 V per period exceeds the range). At normal operation the gate does not act.

The class is pure (no clock, no I/O); it counts its interventions for the status frame.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from mypy_extensions import mypyc_attr

DEFAULT_VOLTAGE_LIMIT_V = 10.0
DEFAULT_RATE_LIMIT_V_S = 5000.0
SAFE_VOLTAGE_V = 0.0


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class SafetyGateSettings:
    """Limits of the gate.

    Attributes:
        voltage_limit_v: u_B, the largest magnitude of a valve command, in V (> 0, finite).
        rate_limit_v_s: the largest rate of change of the command, in V/s (> 0, finite).
    """

    voltage_limit_v: float = DEFAULT_VOLTAGE_LIMIT_V
    rate_limit_v_s: float = DEFAULT_RATE_LIMIT_V_S

    def __post_init__(self) -> None:
        for name in ("voltage_limit_v", "rate_limit_v_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"the {name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"the {name} must be finite and positive, got {value!r}")


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True, slots=True)
class GateResult:
    """What the gate sent and why it differs from the request.

    Attributes:
        voltage_v: the command to transmit in V: finite, within +-voltage_limit_v, never -0.0.
        clamped: the finite request was outside +-voltage_limit_v.
        rate_limited: the (clamped) request was further from the previous output than allowed.
        non_finite: the request was NaN or +-inf and was replaced by 0 V.
        invalid_period: ``dt_s`` was NaN, infinite or negative; 0 V was sent.
    """

    voltage_v: float
    clamped: bool = False
    rate_limited: bool = False
    non_finite: bool = False
    invalid_period: bool = False


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True, slots=True)
class GateCounts:
    """Number of periods each intervention happened since construction or reset."""

    clamped: int = 0
    rate_limited: int = 0
    non_finite: int = 0
    invalid_period: int = 0
    disengaged: int = 0


class SafetyGate:
    """Clamp, rate limit, non-finite guard and engage gate (see the module docstring)."""

    def __init__(self, settings: SafetyGateSettings | None = None) -> None:
        self.settings = settings if settings is not None else SafetyGateSettings()
        self.reset()

    def reset(self) -> None:
        """Output memory back to 0 V and every count back to zero."""
        self._previous_v = SAFE_VOLTAGE_V
        self._clamped = 0
        self._rate_limited = 0
        self._non_finite = 0
        self._invalid_period = 0
        self._disengaged = 0

    @property
    def previous_voltage_v(self) -> float:
        """The last voltage sent (the rate limiter's memory), in V; 0 V after a reset."""
        return self._previous_v

    @property
    def counts(self) -> GateCounts:
        """Interventions so far."""
        return GateCounts(
            clamped=self._clamped,
            rate_limited=self._rate_limited,
            non_finite=self._non_finite,
            invalid_period=self._invalid_period,
            disengaged=self._disengaged,
        )

    def step(self, requested_voltage_v: Any, dt_s: Any, engaged: bool) -> GateResult:
        """Gate one command: ``requested_voltage_v`` in V, ``dt_s`` seconds since the last one
        (``Any``: whatever it is given, a non-number included, is counted, never raised on)."""
        if not engaged:
            self._disengaged += 1
            return self._send_safe(GateResult(SAFE_VOLTAGE_V))
        if not 0.0 <= dt_s < math.inf:  # NaN, infinite or negative
            self._invalid_period += 1
            return self._send_safe(GateResult(SAFE_VOLTAGE_V, invalid_period=True))
        requested_v = (requested_voltage_v if type(requested_voltage_v) is float
                       else _as_float(requested_voltage_v))
        if not math.isfinite(requested_v):
            self._non_finite += 1
            return self._send_safe(GateResult(SAFE_VOLTAGE_V, non_finite=True))
        limit_v = self.settings.voltage_limit_v
        target_v = min(max(requested_v, -limit_v), limit_v)
        clamped = target_v != requested_v
        step_v = self.settings.rate_limit_v_s * dt_s
        previous_v = self._previous_v
        voltage_v = min(max(target_v, previous_v - step_v), previous_v + step_v)
        rate_limited = voltage_v != target_v
        voltage_v += 0.0  # -0.0 -> 0.0; every other value unchanged
        self._clamped += clamped
        self._rate_limited += rate_limited
        self._previous_v = voltage_v
        return GateResult(voltage_v, clamped, rate_limited)  # positional: once per period

    def _send_safe(self, result: GateResult) -> GateResult:
        self._previous_v = SAFE_VOLTAGE_V
        return result


def _as_float(value: object) -> float:
    """``value`` as a float; NaN for anything that is not a real number a float can hold."""
    if type(value) is float:
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan
