"""Controller parameters (paper Table 3 plus the documented discrete-time departures).

Every departure from the paper is named here and in the README:

* ``levant_r1`` = 126 instead of Table 3's 40 (less filter lag; CFC needs it at 200 Hz).
* ``velocity_command_limit_m_s`` = 0.06: Farrell's magnitude limit on the velocity command
  x2c in CFC, PPF and the proposed controller (without it the body reaches 0.3 m/s).
* ``theta_projection``: theta is projected onto [0, theta_max] (bounded adaptation).
* ``nussbaum_zeta_initial`` = 2.0 (N = -1.66, the stabilising lobe for g3 > 0) and a small
  ``nussbaum_adaptation_gain`` instead of zeta(0) = 0 with gain 1.
* ``funnel``: the funnel controllers' funnel re-plans instead of breaking (``replanning``; it
  never triggers on the paper scenario), :mod:`pneusus_hil.control.funnel`.
* ``reference``: x_d(t) may follow the low-passed road (``road_following``); the paper's
  constant ``zero`` is the default, :mod:`pneusus_hil.control.reference`.
* ``proposed_road``: the gains, funnel width and reference of the road-ready proposed
  controller, :mod:`pneusus_hil.control.proposed_road`.

The controllers' knowledge of the plant is the :class:`NominalModel`: nominal mass, no k_a,
no p(t). The baselines use it as their model; the proposed controller uses only u_B and the
nominal mass to form x5 when the measurement path does not know the sprung mass.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

from mypy_extensions import mypyc_attr

from pneusus_hil.config import choice, reject_unknown_keys, replace_numbers, table
from pneusus_hil.control.funnel import BEYOND_WIDEST, FUNNEL_MODES, FunnelSettings
from pneusus_hil.control.lqr import LqrSettings
from pneusus_hil.control.ppf import PerformanceFunction
from pneusus_hil.control.reference import REFERENCE_KINDS, REFERENCE_STARTS, ReferenceSettings
from pneusus_hil.control.skyhook import SkyhookSettings
from pneusus_hil.data_classes import PickledByFields
from pneusus_hil.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class NominalModel(PickledByFields):
    """What the controllers know of the plant (SI): Table 2 values at the nominal mass.

    Compiled, a native class (every controller reads it several times a period; pickled as its
    fields, :class:`~pneusus_hil.data_classes.PickledByFields`)."""

    sprung_mass_kg: float = 550.0
    unsprung_mass_kg: float = 60.0
    suspension_stiffness_n_m: float = 16000.0
    suspension_damping_n_s_m: float = 2300.0
    bellow_initial_height_m: float = 0.18
    bellow_area_m2: float = 0.0047
    gas_constant_j_kg_k: float = 287.5
    polytropic_index: float = 1.4
    air_temperature_k: float = 293.15
    valve_flow_gain_kg_s_v: float = 0.0015
    minimum_bellow_height_m: float = 0.01
    bellow_pressure_limit_pa: float = 3.5e5
    """Pressure band (deviation from static, Pa) beyond which the controllers never push the
    bellow pressure further (:func:`~pneusus_hil.control.base.keep_pressure_in_band`)."""
    bellow_pressure_floor_pa: float = -math.inf
    """The band's lower edge (deviation from static, Pa) where it lies above -limit: -inf (no
    floor of its own) for every controller but ``proposed_road``
    (:attr:`ProposedRoadSettings.pressure_floor_pa`)."""
    rebound_guard_m: float = math.inf
    """Suspension extension x1 - x3 in m beyond which ``proposed_road`` does not fill the bellow
    while the suspension still extends (the rebound stop); inf (no guard) for every other
    controller and by default (:attr:`ProposedRoadSettings.rebound_guard_m`)."""

    def collapse_floor_pa(
        self, x1: float, x2: float, x3: float, x4: float, horizon_s: float
    ) -> float:
        """The lowest bellow-pressure deviation (Pa) from which the design model's suspension
        keeps a non-negative stiffness if the present compression rate went on for
        ``horizon_s`` seconds (:class:`~pneusus_hil.control.base.PressureGuard`).

        In the model (eq. 8, gauge pressure) the air spring's stiffness is gamma P A / h, and
        under compression P h^gamma stays constant, so a bellow at height h and deviation P < 0
        compressed to h_c has the stiffness gamma P A h^gamma / h_c^(1 + gamma); it stays at
        least -k_s while P >= -k_s h_c^(1 + gamma) / (gamma A h^gamma). h_c = h + min(x2 - x4,
        0) horizon_s, not below the model's minimum height."""
        height_m = self.bellow_height_m(x1, x3)
        rate_m_s = x2 - x4
        compressed_m = height_m + rate_m_s * horizon_s if rate_m_s < 0.0 else height_m
        compressed_m = max(compressed_m, self.minimum_bellow_height_m)
        # h_c^(1 + gamma) / h^gamma written as h_c (h_c / h)^gamma: the ratio is at most 1, so
        # no power overflows whatever the (finite) heights.
        gamma = self.polytropic_index
        ratio = compressed_m / height_m
        return -self.suspension_stiffness_n_m * compressed_m * ratio**gamma / (
            gamma * self.bellow_area_m2
        )

    def pressure_band_pa(self) -> tuple[float, float]:
        """(lowest, highest) bellow-pressure deviation in Pa the controllers drive towards."""
        limit = self.bellow_pressure_limit_pa
        return max(self.bellow_pressure_floor_pa, -limit), limit

    def f2(self, x1: float, x2: float, x3: float, x4: float) -> float:
        """f2 = (-k_s (x1 - x3) - c_a (x2 - x4)) / m_s in m/s^2 (eq. 18)."""
        return (
            -self.suspension_stiffness_n_m * (x1 - x3) - self.suspension_damping_n_s_m * (x2 - x4)
        ) / self.sprung_mass_kg

    def bellow_height_m(self, x1: float, x3: float) -> float:
        """z_as0 + x1 - x3, floored for numerical safety."""
        return max(self.bellow_initial_height_m + x1 - x3, self.minimum_bellow_height_m)

    def f3(self, x1: float, x2: float, x3: float, x4: float, x5: float) -> float:
        """f3 = -gamma x5 (x2 - x4) / (z_as0 + x1 - x3) in m/s^3 (eq. 18)."""
        return -self.polytropic_index * x5 * (x2 - x4) / self.bellow_height_m(x1, x3)

    def g3(self, x1: float, x3: float) -> float:
        """g3 = gamma R T sigma_sv q_as / (m_s (z_as0 + x1 - x3)) in m/s^3 per V (eq. 18)."""
        return (
            self.polytropic_index
            * self.gas_constant_j_kg_k
            * self.air_temperature_k
            * self.valve_flow_gain_kg_s_v
            / (self.sprung_mass_kg * self.bellow_height_m(x1, x3))
        )


def _road_reference() -> ReferenceSettings:
    return ReferenceSettings(
        kind="road_following", cutoff_hz=0.5, damping=1.0, high_cutoff_hz=1.2,
        demand_time_constant_s=3.0, demand_full_fraction=0.5, prefilter_cutoff_hz=4.0,
        start="body", start_cutoff_hz=0.5,
    )


#: ``velocity_error_rate`` of ``[controller.proposed_road]``.
VELOCITY_ERROR_RATES: tuple[str, ...] = ("model", "filter")
#: ``saturation_compensation`` of ``[controller.proposed_road]``.
SATURATION_COMPENSATIONS: tuple[str, ...] = ("auxiliary", "off")
#: Defaults of proposed_road's auxiliary system for the valve's bound (1/s and V).
SATURATION_COMPENSATION_DECAY_RATE_1_S = 9.0
SATURATION_COMPENSATION_EXCESS_LIMIT_V = 20.0


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class ProposedRoadSettings:
    """What ``proposed_road`` changes in the shared parameters (SI; see
    :mod:`pneusus_hil.control.proposed_road` for why, with the measurements).

    Attributes:
        k1, k2, k3: its backstepping gains in 1/s (the paper's are 35, 25, 10).
        rho_inf_m: its funnel's steady-state half-width in m (the paper's is 2.9 mm).
        reference: its x_d(t): road-following, cut-off scheduled on the valve demand, behind
            a 4 Hz first-order pre-filter of the wheel height (third order), starting on
            the body's height and velocity.
        pressure_floor_pa: the lowest bellow-pressure deviation from static in Pa it vents
            to. The default is the bottom of SensorBellowPressure's DBC range, -204 kPa, in
            the paper plant's coordinates (static pressure 0): below it the pressure sensor
            reads a saturated value and the daemon's range guard closes the valve, so a
            design that vents further offline plans a ride the car cannot have. On a
            physical corner it lies 2.04 bar below the static pressure (3-7 bar gauge at
            rest), above vacuum.
        velocity_error_rate: where the rate of alpha2's -k2 e2 term comes from: ``model``
            (x2' = x5 + f2 of the design model, eq. 18) or ``filter`` (the x5 command
            filter's derivative of the measured or estimated body velocity, as the paper and
            the other variants).
        replan_fraction: the fraction of the current funnel bound at which its funnel
            re-plans, and at which the re-planned funnel puts e1 (its ``trigger_fraction``
            and ``restart_fraction``; the shared ``[controller.funnel]`` default is 0.97).
            0.8 keeps the PPF transform's gain at a re-plan at 1 / (1 - 0.8^2) = 2.8 times its
            gain at e1 = 0 (17 times at 0.97), so a body that the valve cannot hold on a long
            road wave does not ride at a funnel edge where the law asks for bursts (measured
            in :mod:`pneusus_hil.control.proposed_road`, item 11).
        rebound_guard_m: a suspension extension x1 - x3 in m beyond which it does not fill
            the bellow while the suspension still extends (x2 > x4), so the command does not
            drive the corner into its rebound stop; 0 (the default): no guard. A trade,
            measured in :mod:`pneusus_hil.control.proposed_road` (item 10).
        feed_forward_guard_rho_inf: a tracking error |e1|, in multiples of ``rho_inf_m``,
            beyond which, while the body moves away from its reference, the x5 command's own
            rate may cancel the x5 feedback but not reverse it (fully from one rho_inf_m
            further out and a relative velocity of 5 cm/s); 0: no guard. Measured in
            :mod:`pneusus_hil.control.proposed_road` (item 13).
        feed_forward_guard_travel_m: the suspension travel from ride height (m) beyond which
            that guard gives way where the x5 feedback would push the suspension further
            towards its stop (fully 1 cm further), so the guard is gone before the stops
            4 cm from ride height on both plants.
        saturation_compensation: ``auxiliary`` (an auxiliary system for the valve's bound:
            the part of the x5 error that the bound and the guards caused is kept out of z3
            and fed to omega2; :mod:`pneusus_hil.control.proposed`) or ``off`` (the law
            before, float for float). Measured in :mod:`pneusus_hil.control.proposed_road`
            (item 17).
        saturation_compensation_decay_rate_1_s: the decay rate of that auxiliary state in 1/s
            (default 9, three times the default k3; it does not follow k3).
        saturation_compensation_excess_limit_v: the most of the command beyond what was
            applied (V, either sign) that the auxiliary state takes in; default 20 V, twice
            the valve's bound.
    """

    k1: float = 3.0
    k2: float = 15.0
    k3: float = 3.0
    rho_inf_m: float = 0.01
    pressure_floor_pa: float = -2.04e5
    reference: ReferenceSettings = field(default_factory=_road_reference)
    velocity_error_rate: str = "model"
    rebound_guard_m: float = 0.0
    replan_fraction: float = 0.8
    feed_forward_guard_rho_inf: float = 2.0
    feed_forward_guard_travel_m: float = 0.025
    saturation_compensation: str = "auxiliary"
    saturation_compensation_decay_rate_1_s: float = SATURATION_COMPENSATION_DECAY_RATE_1_S
    saturation_compensation_excess_limit_v: float = SATURATION_COMPENSATION_EXCESS_LIMIT_V

    def __post_init__(self) -> None:
        if self.velocity_error_rate not in VELOCITY_ERROR_RATES:
            raise ValueError(f"velocity_error_rate = {self.velocity_error_rate!r}: one of "
                             f"{', '.join(VELOCITY_ERROR_RATES)}")
        if self.saturation_compensation not in SATURATION_COMPENSATIONS:
            raise ValueError(f"saturation_compensation = {self.saturation_compensation!r}: "
                             f"one of {', '.join(SATURATION_COMPENSATIONS)}")


_GAIN_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "k1": (1e-6, 1e4),
    "k2": (1e-6, 1e4),
    "k3": (1e-6, 1e4),
    "levant_r1": (1e-6, 1e6),
    "levant_r2": (1e-6, 1e7),
    "r2": (1e-6, 1e3),
    "r3": (1e-6, 1e3),
    "adaptation_gain": (0.0, 1e3),
    "leakage": (0.0, 1e3),
    "node_count": (1, 200),
    "rbf_width_fraction": (1e-3, 10.0),
    "velocity_command_limit_m_s": (1e-4, 10.0),
    "saturation_bound_v": (1e-3, 100.0),
    "nussbaum_zeta_initial": (-100.0, 100.0),
    "nussbaum_adaptation_gain": (0.0, 100.0),
    "desired_height_m": (-0.2, 0.2),
    "collapse_horizon_s": (0.0, 1.0),
    "deflection_balance_time_constant_s": (0.0, 60.0),
    "deflection_balance_start_m": (0.0, 1.0),
    "deflection_balance_width_m": (1e-4, 1.0),
}


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class ControllerParameters:
    """Gains and design constants shared by the five controllers (SI where dimensional).

    Attributes:
        k1, k2, k3: backstepping gains (Table 3: 35, 25, 10), 1/s.
        levant_r1, levant_r2: Levant command-filter gains R1, R2 (Table 3: 40, 100).
        r2, r3: Young's-inequality constants of the NN terms (Table 3: 0.1, 0.1).
        adaptation_gain: m of eq. (67) (Table 3: 1).
        leakage: q of eq. (67) (Table 3: 1), 1/s.
        node_count: n, RBF nodes per network (Table 3: 20).
        rbf_width_fraction: RBF width per axis as a fraction of the operating range.
        velocity_command_limit_m_s: magnitude limit of the velocity command x2c.
        saturation_bound_v: u_B of eq. (12).
        nussbaum_zeta_initial: zeta(0).
        nussbaum_adaptation_gain: gain on zeta' = gain z3 w (paper: 1).
        desired_height_m: x_d, constant body-height set point (the offset of every
            reference kind).
        collapse_horizon_s: how far ahead (s) the pressure guard of every active controller
            looks at the present compression rate (:class:`~pneusus_hil.control.base.
            PressureGuard`, a departure from the paper): no venting at or below the pressure
            from which the design model's suspension would lose its stiffness.
        deflection_balance_time_constant_s, deflection_balance_start_m,
        deflection_balance_width_m: the ride-height balance of the road-ready controllers
            (proposed_road, sky-hook, LQR; :mod:`pneusus_hil.control.balance`, a departure
            from the paper): with the mean suspension deflection (this time constant, s) more
            than the start (m) off ``desired_height_m``, the command that would move it
            further is scaled down to 0 over the width (m). Time constant 0: off.
        performance: the prescribed performance funnel (PPF and proposed controllers).
        nominal: the nominal plant model the controllers use.
        reference: how x_d(t) is formed (``zero``, the paper, by default).
        funnel: what the funnel controllers do near the funnel edge (``replanning`` by
            default; ``paper`` lets the funnel break as the paper's design does).
        proposed_road: what ``proposed_road`` changes (gains, funnel width, reference).
        skyhook, lqr: settings of the sky-hook and LQR controllers (sub-tables
            ``[controller.skyhook]``, ``[controller.lqr]``; see their modules).
    """

    k1: float = 35.0
    k2: float = 25.0
    k3: float = 10.0
    levant_r1: float = 126.0
    levant_r2: float = 100.0
    r2: float = 0.1
    r3: float = 0.1
    adaptation_gain: float = 1.0
    leakage: float = 1.0
    node_count: int = 20
    rbf_width_fraction: float = 0.5
    velocity_command_limit_m_s: float = 0.06
    saturation_bound_v: float = 10.0
    nussbaum_zeta_initial: float = 2.0
    nussbaum_adaptation_gain: float = 0.0
    desired_height_m: float = 0.0
    collapse_horizon_s: float = 0.05
    deflection_balance_time_constant_s: float = 1.0
    deflection_balance_start_m: float = 0.01
    deflection_balance_width_m: float = 0.01
    performance: PerformanceFunction = field(default_factory=PerformanceFunction)
    nominal: NominalModel = field(default_factory=NominalModel)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    funnel: FunnelSettings = field(default_factory=FunnelSettings)
    proposed_road: ProposedRoadSettings = field(default_factory=ProposedRoadSettings)
    skyhook: SkyhookSettings = field(default_factory=SkyhookSettings)
    lqr: LqrSettings = field(default_factory=LqrSettings)

    @classmethod
    def from_table(
        cls, values: dict, prefix: str = "controller.", source: str | None = None
    ) -> ControllerParameters:
        """Build from a TOML table: gains at the top level, ``performance``, ``reference``,
        ``funnel``, ``proposed_road`` (with its own ``reference``), ``skyhook`` and ``lqr`` as
        sub-tables; every field is validated and unknown fields are rejected."""
        values = dict(table(values, prefix.rstrip("."), source))
        sub_tables = {
            name: values.pop(name, None)
            for name in ("performance", "reference", "funnel", "proposed_road", "skyhook", "lqr")
        }
        result = replace_numbers(cls(), values, prefix, source, _GAIN_BOUNDS)
        changes: dict[str, Any] = {
            name: kind.from_table(sub_tables[name], f"{prefix}{name}.", source)
            for name, kind in (("skyhook", SkyhookSettings), ("lqr", LqrSettings))
            if sub_tables[name] is not None
        }
        if sub_tables["performance"] is not None:
            changes["performance"] = _sub_table(
                result.performance, sub_tables["performance"], f"{prefix}performance", source,
                _PERFORMANCE_BOUNDS, {},
            )
        if sub_tables["reference"] is not None:
            changes["reference"] = _sub_table(
                result.reference, sub_tables["reference"], f"{prefix}reference", source,
                _REFERENCE_BOUNDS, _REFERENCE_CHOICES,
            )
        if sub_tables["funnel"] is not None:
            changes["funnel"] = _sub_table(
                result.funnel, sub_tables["funnel"], f"{prefix}funnel", source,
                _FUNNEL_BOUNDS, {"mode": FUNNEL_MODES, "beyond_widest": BEYOND_WIDEST},
            )
        if sub_tables["proposed_road"] is not None:
            changes["proposed_road"] = _road_table(
                result.proposed_road, sub_tables["proposed_road"], f"{prefix}proposed_road", source
            )
        return dataclasses.replace(result, **changes) if changes else result


_PERFORMANCE_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "rho_0_m": (1e-6, 1.0),
    "rho_inf_m": (1e-6, 1.0),
    "decay_rate_1_s": (1e-6, 1e3),
    "kappa_lower": (1e-6, 10.0),
    "kappa_upper": (1e-6, 10.0),
}
_REFERENCE_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "cutoff_hz": (1e-3, 50.0),
    "damping": (0.05, 10.0),
    "sine_amplitude_m": (-0.1, 0.1),
    "sine_frequency_hz": (0.0, 50.0),
    "high_cutoff_hz": (0.0, 50.0),
    "start_cutoff_hz": (1e-3, 50.0),
    "demand_time_constant_s": (1e-3, 100.0),
    "demand_full_fraction": (1e-3, 1.0),
    "prefilter_cutoff_hz": (0.0, 50.0),
    "travel_demand_start_m": (0.0, 1.0),
    "travel_demand_full_m": (0.0, 1.0),
    "travel_demand_mean_time_s": (1e-3, 100.0),
}
#: The string fields of a ``reference`` table and their allowed values.
_REFERENCE_CHOICES: dict[str, tuple[str, ...]] = {
    "kind": REFERENCE_KINDS, "start": REFERENCE_STARTS}

_ROAD_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "k1": (1e-6, 1e4),
    "k2": (1e-6, 1e4),
    "k3": (1e-6, 1e4),
    "rho_inf_m": (1e-6, 1.0),
    "pressure_floor_pa": (-1e6, 0.0),
    "rebound_guard_m": (0.0, 1.0),
    "replan_fraction": (0.05, 0.99),
    "feed_forward_guard_rho_inf": (0.0, 100.0),
    "feed_forward_guard_travel_m": (0.0, 1.0),
    "saturation_compensation_decay_rate_1_s": (1e-3, 1e4),
    "saturation_compensation_excess_limit_v": (1e-3, 1e6),
}
#: The string fields of ``[controller.proposed_road]`` and their allowed values.
_ROAD_CHOICES: dict[str, tuple[str, ...]] = {
    "velocity_error_rate": VELOCITY_ERROR_RATES,
    "saturation_compensation": SATURATION_COMPENSATIONS,
}
_FUNNEL_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "trigger_fraction": (0.05, 0.99),
    "restart_fraction": (0.05, 0.99),
    "maximum_rho_0_m": (1e-4, 1.0),
    "saturation_time_s": (1e-3, 60.0),
    "move_reference_limit_s": (1e-3, 60.0),
}


def _sub_table(
    current: T,
    raw: object,
    name: str,
    source: str | None,
    bounds: dict[str, tuple[float | None, float | None]],
    choices: dict[str, tuple[str, ...]],
) -> T:
    """``current`` with the fields of the TOML sub-table ``raw`` replaced, all validated."""
    values = dict(table(raw, name, source))
    reject_unknown_keys(values, (*bounds, *choices), f"{name}.", source)
    picked = {key: choice(values.pop(key), f"{name}.{key}", allowed, source)
              for key, allowed in choices.items() if key in values}
    try:
        result: Any = replace_numbers(current, values, f"{name}.", source, bounds)
        return dataclasses.replace(result, **picked)  # type: ignore[no-any-return]
    except ValueError as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(name, dict(raw), str(error), source) from None  # type: ignore[call-overload]


def _road_table(
    current: ProposedRoadSettings, raw: object, name: str, source: str | None
) -> ProposedRoadSettings:
    """``[controller.proposed_road]``: gains, funnel width, pressure floor, the velocity
    error's rate and its ``reference`` sub-table."""
    values = dict(table(raw, name, source))
    reject_unknown_keys(values, (*_ROAD_BOUNDS, "reference", *_ROAD_CHOICES),
                        f"{name}.", source)
    reference = values.pop("reference", None)
    result = _sub_table(current, values, name, source, _ROAD_BOUNDS, _ROAD_CHOICES)
    if reference is not None:
        result = dataclasses.replace(result, reference=_sub_table(
            result.reference, reference, f"{name}.reference", source,
            _REFERENCE_BOUNDS, _REFERENCE_CHOICES,
        ))
    return result
