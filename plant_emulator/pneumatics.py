"""Pneumatic building blocks of the physical plant: ISO 6358 flow, 5/3 spool ports, polytropic air.

Every function takes a math namespace ``ops`` (:mod:`plant_emulator.ops`) so that it evaluates
on floats and on CasADi symbols alike. Pressures are ABSOLUTE in Pa, temperatures in K, mass
flows in kg/s.

ISO 6358 (sonic conductance C in m^3/(s Pa), critical pressure ratio b), with upstream
pressure p1, upstream temperature T1, downstream pressure p2 and r = p2 / p1::

    q_m = C rho0 p1 sqrt(T0 / T1) phi(r)
    phi(r) = 1                                      r <= b            (choked)
    phi(r) = sqrt(1 - ((r - b) / (1 - b))^2)        b < r <= r_lam    (subsonic)
    phi(r) = (1 - r) / (1 - r_lam) phi(r_lam)       r_lam < r <= 1    (laminar)

rho0 = 1.185 kg/m^3 and T0 = 293.15 K are the standard reference atmosphere of ISO 8778
(ANR). The laminar branch (Sanville's extension, as in common ISO 6358 orifice models, r_lam
0.995-0.999) replaces the infinite slope of the subsonic branch at r = 1 by a straight line
to zero flow, so that the flow is Lipschitz in the pressures and a valve that equalises two
volumes does not chatter under a fixed-step integrator. It is continuous at r_lam; with
r_lam = 0.999 it changes the flow only within 0.1 % of pressure equality. Flow reverses when
p2 > p1 (the orifice is symmetric).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from plant_emulator.ops import SCALAR_OPS, MathOps

ISO_REFERENCE_DENSITY_KG_M3 = 1.185
"""rho0 of ISO 8778 (standard reference atmosphere, ANR), kg/m^3."""

ISO_REFERENCE_TEMPERATURE_K = 293.15
"""T0 of ISO 8778, K."""

ISO_REFERENCE_PRESSURE_PA = 100_000.0
"""p0 of ISO 8778, Pa (used only to express mass flows as ANR volume flows)."""

STANDARD_ATMOSPHERE_PA = 101_325.0
"""Default ambient (exhaust) pressure, Pa absolute."""


@dataclass(frozen=True)
class Iso6358Orifice:
    """One flow path of ISO 6358 characteristics, scaled by an opening fraction 0..1.

    The opening scales the sonic conductance (C_eff = opening C) and keeps b: the usual
    simplification for a proportional spool whose metering edge grows with its travel.

    Attributes:
        sonic_conductance_m3_s_pa: C of the fully open path, m^3/(s Pa).
        critical_pressure_ratio: b, 0 <= b < r_lam.
        laminar_pressure_ratio: r_lam, b < r_lam < 1.
    """

    sonic_conductance_m3_s_pa: float
    critical_pressure_ratio: float
    laminar_pressure_ratio: float = 0.999
    _laminar_slope: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        b, lam = self.critical_pressure_ratio, self.laminar_pressure_ratio
        if not (self.sonic_conductance_m3_s_pa >= 0.0):
            raise ValueError(
                f"the sonic conductance must be >= 0, not {self.sonic_conductance_m3_s_pa!r}"
            )
        if not (0.0 <= b < lam < 1.0):
            raise ValueError(f"ISO 6358 needs 0 <= b < r_lam < 1, not b = {b!r}, r_lam = {lam!r}")
        # phi(r_lam) / (1 - r_lam): the laminar branch is this times (1 - r).
        x = (lam - b) / (1.0 - b)
        object.__setattr__(self, "_laminar_slope", (1.0 - x * x) ** 0.5 / (1.0 - lam))

    def flow_function(self, ops: MathOps, pressure_ratio: Any) -> Any:
        """phi(r) of the module docstring for 0 <= r <= 1 (dimensionless, 0..1)."""
        b = self.critical_pressure_ratio
        x = (pressure_ratio - b) / (1.0 - b)
        subsonic = ops.sqrt(ops.fmax(1.0 - x * x, 0.0))
        laminar = self._laminar_slope * ops.fmax(1.0 - pressure_ratio, 0.0)
        return ops.if_else(
            pressure_ratio <= b,
            1.0,
            ops.if_else(pressure_ratio <= self.laminar_pressure_ratio, subsonic, laminar),
        )

    def mass_flow_kg_s(
        self,
        ops: MathOps,
        opening: Any,
        pressure_a_pa: Any,
        temperature_a_k: Any,
        pressure_b_pa: Any,
        temperature_b_k: Any,
    ) -> Any:
        """Signed mass flow from port a to port b in kg/s (negative: from b to a).

        The upstream side is the one at the higher absolute pressure; its temperature enters
        sqrt(T0 / T1). ``opening`` (0..1) scales the conductance.
        """
        forward = pressure_a_pa >= pressure_b_pa
        upstream_pa = ops.fmax(pressure_a_pa, pressure_b_pa)
        downstream_pa = ops.fmin(pressure_a_pa, pressure_b_pa)
        upstream_k = ops.if_else(forward, temperature_a_k, temperature_b_k)
        ratio = downstream_pa / ops.fmax(upstream_pa, 1e-9)
        magnitude = (
            opening
            * self.sonic_conductance_m3_s_pa
            * ISO_REFERENCE_DENSITY_KG_M3
            * upstream_pa
            * ops.sqrt(ISO_REFERENCE_TEMPERATURE_K / upstream_k)
            * self.flow_function(ops, ratio)
        )
        return ops.if_else(forward, magnitude, -magnitude)


def spool_openings(ops: MathOps, spool_position: Any, dead_band: float) -> tuple[Any, Any]:
    """(supply->bellow, bellow->exhaust) opening fractions of a 5/3 spool, each 0..1.

    ``spool_position`` is the normalised spool travel, -1..1 (+1: fully towards supply). The
    spool overlaps both metering edges by ``dead_band`` (the dead band as a fraction of full
    travel, dead band voltage / voltage limit): a port opens only beyond it, and linearly to
    full opening at full travel::

        supply  = max(s - d, 0) / (1 - d)
        exhaust = max(-s - d, 0) / (1 - d)

    The position is clamped to -1..1 first (an RK4 stage may overshoot it slightly).
    """
    position = ops.fmin(ops.fmax(spool_position, -1.0), 1.0)
    scale = 1.0 / (1.0 - dead_band)
    supply = ops.fmax(position - dead_band, 0.0) * scale
    exhaust = ops.fmax(-position - dead_band, 0.0) * scale
    return supply, exhaust


def anr_volume_flow_l_min(mass_flow_kg_s: float) -> float:
    """A mass flow expressed as litres per minute of ISO 8778 reference air (ANR)."""
    return mass_flow_kg_s / ISO_REFERENCE_DENSITY_KG_M3 * 60_000.0


def nominal_flow_l_min(
    orifice: Iso6358Orifice, ambient_pa: float = STANDARD_ATMOSPHERE_PA
) -> float:
    """Standard nominal flow of a fully open path: 6 bar gauge upstream, 1 bar drop, 293.15 K."""
    upstream_pa = ambient_pa + 6e5
    flow = orifice.mass_flow_kg_s(
        SCALAR_OPS, 1.0, upstream_pa, ISO_REFERENCE_TEMPERATURE_K, upstream_pa - 1e5,
        ISO_REFERENCE_TEMPERATURE_K,
    )
    return anr_volume_flow_l_min(flow)
