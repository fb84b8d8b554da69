"""Prescribed performance function and error transformation (paper eqs. 28-34).

rho(t) = (rho_0 - rho_inf) exp(-phi t) + rho_inf bounds the tracking error by
-kappa_lower rho(t) < e1 < kappa_upper rho(t). The transformed error z1 = S^-1(e1 / rho) of
eq. (33) is finite exactly while e1 is strictly inside the funnel.

This is the designed funnel and its math; the stateful front end every funnel controller uses
(current plan, re-planning, touch and re-plan counts) is
:class:`pneusus_hil.control.funnel.PpfFrontEnd`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mypy_extensions import mypyc_attr


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class PerformanceFunction:
    """The funnel rho(t) of eq. (28) with the asymmetric bounds of eq. (29).

    Attributes:
        rho_0_m: rho(0), initial half-width scale in m.
        rho_inf_m: steady-state half-width scale in m (must be below rho_0_m).
        decay_rate_1_s: phi, exponential convergence rate in 1/s.
        kappa_lower: bound factor below zero (e1 > -kappa_lower rho).
        kappa_upper: bound factor above zero (e1 < kappa_upper rho).
    """

    rho_0_m: float = 0.058
    rho_inf_m: float = 0.0029
    decay_rate_1_s: float = 1.5
    kappa_lower: float = 0.98
    kappa_upper: float = 0.98

    def __post_init__(self) -> None:
        if not self.rho_0_m > self.rho_inf_m > 0.0:
            raise ValueError("the funnel needs rho_0_m > rho_inf_m > 0")
        if self.decay_rate_1_s <= 0.0 or self.kappa_lower <= 0.0 or self.kappa_upper <= 0.0:
            raise ValueError("the decay rate and both kappa factors must be positive")

    def rho_m(self, t_s: float) -> float:
        """rho(t) in m."""
        return (self.rho_0_m - self.rho_inf_m) * math.exp(
            -self.decay_rate_1_s * t_s
        ) + self.rho_inf_m

    def rho_m_values(self, times_s: list[float]) -> list[float]:
        """rho(t) in m at each of ``times_s`` (s): the same floats as :meth:`rho_m` one by one,
        in one (compiled) loop."""
        gap_m = self.rho_0_m - self.rho_inf_m
        decay_rate_1_s = self.decay_rate_1_s
        rho_inf_m = self.rho_inf_m
        return [gap_m * math.exp(-decay_rate_1_s * t_s) + rho_inf_m for t_s in times_s]

    def rho_rate_m_s(self, t_s: float) -> float:
        """d rho / dt in m/s."""
        return (
            -self.decay_rate_1_s
            * (self.rho_0_m - self.rho_inf_m)
            * math.exp(-self.decay_rate_1_s * t_s)
        )

    def upper_m(self, t_s: float) -> float:
        """Upper funnel edge kappa_upper rho(t) in m."""
        return self.kappa_upper * self.rho_m(t_s)

    def lower_m(self, t_s: float) -> float:
        """Lower funnel edge -kappa_lower rho(t) in m."""
        return -self.kappa_lower * self.rho_m(t_s)

    def transform(self, beta: float) -> float:
        """z1 = S^-1(beta) = 0.5 ln((beta + kappa_lower) / (kappa_upper - beta)), eq. (33).

        ``beta = e1 / rho`` must lie strictly inside (-kappa_lower, kappa_upper).
        """
        return 0.5 * math.log((beta + self.kappa_lower) / (self.kappa_upper - beta))

    def inverse(self, z1: float) -> float:
        """beta = S(z1) = (kappa_upper e^z1 - kappa_lower e^-z1) / (e^z1 + e^-z1), eq. (30)."""
        if z1 > 0.0:
            decay = math.exp(-2.0 * z1)
            return (self.kappa_upper - self.kappa_lower * decay) / (1.0 + decay)
        growth = math.exp(2.0 * z1)
        return (self.kappa_upper * growth - self.kappa_lower) / (growth + 1.0)

    def transform_gain(self, beta: float, rho_m: float) -> float:
        """varsigma = dz1/d(e1) = (1 / (2 rho)) (1/(beta + kappa_lower) + 1/(kappa_upper - beta)).

        Eq. (34) in 1/m; positive inside the funnel and unbounded at its edges.
        """
        return 0.5 / rho_m * (1.0 / (beta + self.kappa_lower) + 1.0 / (self.kappa_upper - beta))

    def clamp_beta(self, beta: float, margin: float = 1e-6) -> tuple[float, bool]:
        """Clamp beta just inside the funnel for numerical safety; report whether it touched."""
        low = -self.kappa_lower + margin
        high = self.kappa_upper - margin
        if beta < low:
            return low, True
        if beta > high:
            return high, True
        return beta, False
