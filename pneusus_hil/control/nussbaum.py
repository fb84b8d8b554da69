"""Nussbaum-type gain N(zeta) = zeta^2 cos(zeta) (paper Lemma 2).

Its lobes alternate sign at zeta = pi/2 + k pi and grow like zeta^2, so that the running mean
(1/s) int_0^s N lim-sups to +inf and lim-infs to -inf. With a positive control gain g3 the
stabilising lobe is where N < 0, the first one being zeta in (pi/2, 3 pi/2).
"""

from __future__ import annotations

import math


def nussbaum_gain(zeta: float) -> float:
    """N(zeta) = zeta^2 cos(zeta), dimensionless."""
    return zeta * zeta * math.cos(zeta)


def nussbaum_integral(zeta: float) -> float:
    """int_0^zeta s^2 cos(s) ds = zeta^2 sin zeta + 2 zeta cos zeta - 2 sin zeta (closed form)."""
    return zeta * zeta * math.sin(zeta) + 2.0 * zeta * math.cos(zeta) - 2.0 * math.sin(zeta)
