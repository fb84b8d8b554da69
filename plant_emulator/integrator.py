"""Fixed-step fourth-order Runge-Kutta integration under a zero-order-held valve command."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

Derivative = Callable[[float, Sequence[float], float], tuple[float, ...]]


def substeps_for(period_s: float, maximum_step_s: float) -> int:
    """Number of equal RK4 substeps so that none is longer than ``maximum_step_s``."""
    if period_s <= 0.0 or maximum_step_s <= 0.0:
        raise ValueError("the period and the maximum step must be positive")
    return max(1, math.ceil(period_s / maximum_step_s - 1e-9))


def rk4_hold(
    derivative: Derivative,
    t_s: float,
    state: Sequence[float],
    valve_voltage_v: float,
    period_s: float,
    substeps: int,
) -> tuple[float, ...]:
    """Advance ``state`` by ``period_s`` from ``t_s`` in ``substeps`` RK4 steps, u held."""
    h = period_s / substeps
    half = 0.5 * h
    x = tuple(state)
    t = t_s
    u = valve_voltage_v
    for _ in range(substeps):
        k1 = derivative(t, x, u)
        k2 = derivative(t + half, tuple(a + half * b for a, b in zip(x, k1, strict=True)), u)
        k3 = derivative(t + half, tuple(a + half * b for a, b in zip(x, k2, strict=True)), u)
        k4 = derivative(t + h, tuple(a + h * b for a, b in zip(x, k3, strict=True)), u)
        x = tuple(
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
        )
        t = t_s + h * (_ + 1)
    return x
