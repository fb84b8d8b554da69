"""Input saturation u = sat(v) of eq. (12) and its smooth erf form of eqs. (13)-(14).

The controller applies the exact saturation; the erf form is what the paper's proof uses
(h_v v + d(v)) and is provided for analysis and tests.
"""

from __future__ import annotations

import math


def saturate(value: float, bound: float) -> float:
    """Clamp ``value`` to [-bound, bound]; a non-finite value maps to 0 (the safe command).

    Exact at the bounds: ``saturate(bound, bound) == bound``.
    """
    if bound <= 0.0:
        raise ValueError("the saturation bound must be positive")
    if -bound <= value <= bound:
        return value  # the common case first (False for NaN: handled below)
    if not math.isfinite(value):
        return 0.0 if math.isnan(value) else math.copysign(bound, value)
    if value > bound:
        return bound
    if value < -bound:
        return -bound
    return value


def smooth_saturation(value: float, bound: float) -> float:
    """u_B erf(sqrt(pi) v / (2 u_B)): slope 1 at 0, tends to +-u_B, differentiable everywhere."""
    if bound <= 0.0:
        raise ValueError("the saturation bound must be positive")
    return bound * math.erf(math.sqrt(math.pi) * value / (2.0 * bound))


def is_saturated(value: float, bound: float) -> bool:
    """True when ``value`` is at or beyond the bound, where sat() no longer follows it."""
    return abs(value) >= bound
