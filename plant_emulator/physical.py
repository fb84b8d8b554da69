"""A physical air-spring quarter car: gravity, absolute pressure, ISO 6358 5/3 valve, bump stops.

Design note. The paper's plant (:mod:`plant_emulator.model`) is the controllers' own design
model (gauge-deviation pressure, linear valve, no gravity, negative air-spring stiffness far
below the static pressure). This plant is built from the physics of a real air-assisted corner
so that controllers can be validated against something they were not designed on.

State (SI), :data:`STATE_NAMES`::

    0 body_height_m           z_s, from the rest position at the reference load, up positive
    1 body_velocity_m_s       z_s'
    2 wheel_height_m          z_u, likewise
    3 wheel_velocity_m_s      z_u'
    4 air_mass_kg             m_a, air in bellow (and reservoir): the integrated pneumatic state
    5 spool_position          s, normalised spool travel -1..1 (+1: supply -> bellow)
    6 air_polytropic_constant K = P / rho^n of the air, Pa (m^3/kg)^n (its thermal state)

The reference load is ``mass.mass_kg(0)``; at rest under it every coordinate reads 0 (as the
paper's plant) and the bellow is at its design height z_as0. Equations (d = z_s - z_u)::

    h   = max(z_as0 + d, h_min)                     bellow height
    V   = V_b(h) + V_res,  V_b(h) = int_0^h A       (A constant: V_b = A h)
    rho = m_a / V
    P   = K rho^n                                   polytropic air, ABSOLUTE pressure
    K'  = (R T rho^(1-n) - K) / tau_th              heat exchange: back to T at rest
    F_b = (P - P_atm) A(h)                          bellow force
    F_k = F_0 - k_s d                               coil spring, F_0 at ride height
    F_c = -c_a d'                                   damper
    F_e = (k e_c + k3 e_c^3) - (k e_r + k3 e_r^3)   stops, e_c = max(-d - g_c, 0),
                                                    e_r = max(d - g_r, 0)
    F   = F_b + F_k + F_c + F_e                     suspension force, up on body
    delta = delta_0 + z_r - z_u                     tire compression, delta_0 = (m_0 + m_u) g / k_t
    F_t = k_t delta + c_t delta'  if delta > 0 and that is > 0, else 0   (tire only pushes)
    z_s'' = F / m_s(t) - g
    z_u'' = (F_t - F) / m_u - g
    m_a'  = q_supply - q_exhaust                    ISO 6358 (plant_emulator.pneumatics)
    s'    = (clamp(u / u_max, -1, 1) - s) / tau     spool lag; ports open beyond the dead band

Air. Mass is the integrated state, so the air balance is exact. Faster than the thermal time
constant tau_th (default 3 s, against a 1.1 Hz body mode) the air is polytropic with index n:
P / rho^n = K is frozen and the small-signal stiffness at constant air mass is exactly
n P A^2 / V. Slower than tau_th the heat exchange with the walls moves the gas temperature
T_g = P / (rho R) = K rho^(n-1) / R back to the ambient T (K relaxes to R T rho^(1-n), which is
T_g -> T at the current density), so every rest state, at any load and after any drain or
fill, is ideal gas at T: m_a = P V / (R T). A very large tau_th gives the pure polytropic
closure; n = 1 is isothermal throughout. Inflowing supply air (at T) is not mixed in with its
own enthalpy: the polytropic closure stands in for the energy balance. The exhaust flow uses
the bellow air's temperature T_g.

Evaluation. The right-hand side :meth:`PhysicalQuarterCar.rhs` is written against an
injectable math namespace (:mod:`plant_emulator.ops`): floats (the fast default, no numpy, about
9 us per call) or CasADi symbols. The road and the load are plain functions of time, so they
are evaluated outside and enter as inputs (road height, road velocity, sprung mass);
:meth:`PhysicalQuarterCar.derivative` does that for the integrator. Symbolically::

    x = casadi.SX.sym("x", 7); w = casadi.SX.sym("w", 4)   # u, z_r, z_r', m_s
    f = casadi.Function("f", [x, w], [casadi.vertcat(*car.rhs(casadi_ops(), [x[i] for i in
                        range(7)], w[0], w[1], w[2], w[3]))])

The sensor lag and noise are not in the ODE: :class:`~plant_emulator.physical_sensors.
SensorModel` is stepped once per sample on :meth:`PhysicalQuarterCar.sensor_values`, which
keeps the ODE noise free and at seven states.

Integration notes. The state has seven entries and no pressure: record
:meth:`~PhysicalQuarterCar.bellow_pressure_deviation_pa` (or the gauge pressure) for the
paper's ``bellow_pressure_pa`` column, and give divergence limits for seven states. RK4 with
1 ms steps is accurate to better than 0.1 mm even with the wheel in the air and 23 mm of stop
penetration; 10 ms is the stability edge (``benchmarks/physical_plant.py``). Resting on a stop
(stuck valve) the body and wheel bounce together on the tire at about 2 Hz with a damping
ratio near 0.05: the elastic stop bypasses the damper, only c_t damps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from plant_emulator.model import PlantOutputs, outputs_at
from plant_emulator.ops import SCALAR_OPS, MathOps
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.pneumatics import Iso6358Orifice, spool_openings
from plant_emulator.profiles import MassProfile
from plant_emulator.road import RoadProfile

STATE_NAMES: tuple[str, ...] = (
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "air_mass_kg",
    "spool_position",
    "air_polytropic_constant",
)

_MINIMUM_DENSITY_KG_M3 = 1e-6


class Bellow:
    """Effective area A(h) and volume V(h) of the bellow plus reservoir, for any ``ops``.

    With an area table (heights h_i, areas a_i, slopes s_i) the area is
    A(h) = a_0 + sum_i s_i c_i(h), c_i = clamp(h, h_i, h_i+1) - h_i (constant outside the
    table), and the bellow volume is its exact integral from height 0,
    V_b(h) = a_0 h + sum_i s_i (c_i^2 / 2 + (h_i+1 - h_i) max(h - h_i+1, 0)), since
    dV/dh = A is the virtual-work definition of the effective area.
    """

    def __init__(self, p: PhysicalParameters) -> None:
        self.reservoir_volume_m3 = p.reservoir_volume_m3
        self.constant_area_m2 = p.bellow_area_m2
        heights = p.bellow_area_table_height_m
        areas = p.bellow_area_table_area_m2
        self.segments = tuple(
            (h0, h1, (a1 - a0) / (h1 - h0))
            for h0, h1, a0, a1 in zip(heights, heights[1:], areas, areas[1:], strict=False)
        )
        self.first_area_m2 = areas[0] if areas else p.bellow_area_m2

    def area_m2(self, ops: MathOps, height_m: Any) -> Any:
        """Effective area A(h) in m^2."""
        if not self.segments:
            return self.constant_area_m2
        area = self.first_area_m2
        for h0, h1, slope in self.segments:
            area = area + slope * (ops.fmin(ops.fmax(height_m, h0), h1) - h0)
        return area

    def volume_m3(self, ops: MathOps, height_m: Any) -> Any:
        """Total air volume V_b(h) + V_res in m^3."""
        if not self.segments:
            return self.constant_area_m2 * height_m + self.reservoir_volume_m3
        volume = self.first_area_m2 * height_m + self.reservoir_volume_m3
        for h0, h1, slope in self.segments:
            inside = ops.fmin(ops.fmax(height_m, h0), h1) - h0
            volume = volume + slope * (
                0.5 * inside * inside + (h1 - h0) * ops.fmax(height_m - h1, 0.0)
            )
        return volume


class PhysicalQuarterCar:
    """The physical plant: parameters, road and load profiles; ``derivative`` is pure.

    ``ops`` is the math namespace of :meth:`derivative` (default: floats). For a symbolic
    right-hand side call :meth:`rhs` with :func:`plant_emulator.ops.casadi_ops`.
    """

    state_names: tuple[str, ...] = STATE_NAMES

    def __init__(
        self,
        parameters: PhysicalParameters,
        road: RoadProfile,
        mass: MassProfile,
        ops: MathOps = SCALAR_OPS,
    ) -> None:
        p = parameters
        for field, required in p.inconsistencies():
            raise ValueError(f"{field} = {getattr(p, field)!r}: {required}")
        self.parameters = p
        self.road = road
        self.mass = mass
        self.ops = ops
        self.bellow = Bellow(p)
        self.orifice = Iso6358Orifice(
            p.valve_sonic_conductance_m3_s_pa,
            p.valve_critical_pressure_ratio,
            p.valve_laminar_pressure_ratio,
        )
        self.reference_mass_kg = float(mass.mass_kg(0.0))
        self.ride_area_m2 = float(self.bellow.area_m2(SCALAR_OPS, p.bellow_initial_height_m))
        self.ride_volume_m3 = float(self.bellow.volume_m3(SCALAR_OPS, p.bellow_initial_height_m))
        self.static_tire_compression_m = (
            (self.reference_mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2 / p.tire_stiffness_n_m
        )
        self._check_static(self.reference_mass_kg, self.static_pressure_pa(self.reference_mass_kg))
        self.ambient_r_t = p.gas_constant_j_kg_k * p.air_temperature_k
        self.dead_band = p.valve_dead_band_v / p.valve_voltage_limit_v

    # -- rest state ---------------------------------------------------------------------------

    def static_pressure_pa(self, mass_kg: float) -> float:
        """Absolute bellow pressure that holds ``mass_kg`` at rest at the design ride height.

        A(z_as0) (P - P_atm) + F_0 = m_s g (the tire and the wheel weight do not load the
        bellow).
        """
        p = self.parameters
        return p.atmospheric_pressure_pa + (
            mass_kg * p.gravity_m_s2 - p.spring_force_at_ride_height_n
        ) / self.ride_area_m2

    def _check_static(self, mass_kg: float, pressure_pa: float) -> None:
        p = self.parameters
        if not (p.atmospheric_pressure_pa < pressure_pa < p.supply_pressure_pa):
            raise ValueError(
                f"a sprung mass of {mass_kg:g} kg needs a bellow pressure of {pressure_pa:.6g} Pa "
                f"absolute at ride height; it must lie between the atmosphere "
                f"({p.atmospheric_pressure_pa:g} Pa) and the supply ({p.supply_pressure_pa:g} Pa)"
            )

    def static_state(self, mass_kg: float) -> tuple[float, ...]:
        """Rest state carrying ``mass_kg`` at the design ride height, valve closed.

        The tire is compressed by (m + m_u) g / k_t, so for a load other than the reference one
        both heights sit at -(m - m_0) g / k_t; the air that holds the load is at the ambient
        temperature T: rho = P_static / (R T), m_a = rho V(z_as0), K = R T rho^(1-n).
        """
        pressure_pa = self.static_pressure_pa(mass_kg)
        self._check_static(mass_kg, pressure_pa)
        p = self.parameters
        height_m = -(mass_kg - self.reference_mass_kg) * p.gravity_m_s2 / p.tire_stiffness_n_m
        air_mass_kg, constant = self.air_at(pressure_pa, p.bellow_initial_height_m)
        return (height_m, 0.0, height_m, 0.0, air_mass_kg, 0.0, constant)

    def air_at(
        self, pressure_pa: float, height_m: float, temperature_k: float | None = None
    ) -> tuple[float, float]:
        """(air mass kg, polytropic constant K) of air at ``pressure_pa`` absolute and
        ``temperature_k`` (default: ambient T) in the bellow at ``height_m``."""
        p = self.parameters
        r_t = p.gas_constant_j_kg_k * (p.air_temperature_k if temperature_k is None
                                       else temperature_k)
        density = pressure_pa / r_t
        volume_m3 = self.bellow.volume_m3(SCALAR_OPS, height_m)
        return density * volume_m3, pressure_pa / density**p.polytropic_index

    # -- the ODE ------------------------------------------------------------------------------

    def _air(self, ops: MathOps, state: Sequence[Any]) -> tuple[Any, Any, Any, Any]:
        """(absolute pressure Pa, effective area m^2, density kg/m^3, rho^n) of the air."""
        p = self.parameters
        height_m = ops.fmax(p.bellow_initial_height_m + state[0] - state[2],
                            p.minimum_bellow_height_m)
        volume_m3 = self.bellow.volume_m3(ops, height_m)
        density = ops.fmax(state[4] / volume_m3, _MINIMUM_DENSITY_KG_M3)
        density_n = density**p.polytropic_index
        return state[6] * density_n, self.bellow.area_m2(ops, height_m), density, density_n

    def _flow(self, ops: MathOps, spool_position: Any, pressure_pa: Any, density: Any) -> Any:
        """Net valve mass flow into the bellow, kg/s (ISO 6358 on each side of the spool)."""
        p = self.parameters
        supply, exhaust = spool_openings(ops, spool_position, self.dead_band)
        air_k = pressure_pa / (density * p.gas_constant_j_kg_k)
        inflow = self.orifice.mass_flow_kg_s(
            ops, supply, p.supply_pressure_pa, p.air_temperature_k, pressure_pa, air_k
        )
        outflow = self.orifice.mass_flow_kg_s(
            ops, exhaust, pressure_pa, air_k, p.atmospheric_pressure_pa, p.air_temperature_k
        )
        return inflow - outflow

    def _forces(
        self, ops: MathOps, state: Sequence[Any], road_height_m: Any, road_velocity_m_s: Any
    ) -> tuple[Any, Any, Any, Any, Any, Any]:
        """(suspension force up on body N, tire force N, bellow force N, pressure Pa, density,
        density^n)."""
        p = self.parameters
        pressure_pa, area_m2, density, density_n = self._air(ops, state)
        deflection_m = state[0] - state[2]
        bellow_n = (pressure_pa - p.atmospheric_pressure_pa) * area_m2
        compression_m = ops.fmax(-deflection_m - p.compression_stop_gap_m, 0.0)
        rebound_m = ops.fmax(deflection_m - p.rebound_stop_gap_m, 0.0)
        k, k3 = p.bump_stop_stiffness_n_m, p.bump_stop_cubic_stiffness_n_m3
        suspension_n = (
            bellow_n
            + p.spring_force_at_ride_height_n
            - p.suspension_stiffness_n_m * deflection_m
            - p.suspension_damping_n_s_m * (state[1] - state[3])
            + compression_m * (k + k3 * compression_m * compression_m)
            - rebound_m * (k + k3 * rebound_m * rebound_m)
        )
        tire_compression_m = self.static_tire_compression_m + road_height_m - state[2]
        tire_push_n = p.tire_stiffness_n_m * tire_compression_m + p.tire_damping_n_s_m * (
            road_velocity_m_s - state[3]
        )
        tire_n = ops.if_else(tire_compression_m > 0.0, ops.fmax(tire_push_n, 0.0), 0.0)
        return suspension_n, tire_n, bellow_n, pressure_pa, density, density_n

    def rhs(
        self,
        ops: MathOps,
        state: Sequence[Any],
        valve_voltage_v: Any,
        road_height_m: Any,
        road_velocity_m_s: Any,
        sprung_mass_kg: Any,
    ) -> tuple[Any, ...]:
        """State derivative with road and load given as inputs (floats or symbols)."""
        p = self.parameters
        suspension_n, tire_n, _, pressure_pa, density, density_n = self._forces(
            ops, state, road_height_m, road_velocity_m_s
        )
        command = ops.fmin(ops.fmax(valve_voltage_v / p.valve_voltage_limit_v, -1.0), 1.0)
        return (
            state[1],
            suspension_n / sprung_mass_kg - p.gravity_m_s2,
            state[3],
            (tire_n - suspension_n) / p.unsprung_mass_kg - p.gravity_m_s2,
            self._flow(ops, state[5], pressure_pa, density),
            (command - state[5]) / p.valve_time_constant_s,
            (self.ambient_r_t * density / density_n - state[6]) / p.thermal_time_constant_s,
        )

    def derivative(
        self, t_s: float, state: Sequence[float], valve_voltage_v: float
    ) -> tuple[float, ...]:
        """Time derivative of ``state`` at ``t_s`` under the valve command ``valve_voltage_v``."""
        return self.rhs(
            self.ops,
            state,
            valve_voltage_v,
            self.road.height_m(t_s),
            self.road.velocity_m_s(t_s),
            self.mass.mass_kg(t_s),
        )

    # -- derived quantities -------------------------------------------------------------------

    def pressure_pa(self, state: Sequence[float]) -> float:
        """ABSOLUTE bellow pressure in Pa."""
        return self._air(SCALAR_OPS, state)[0]

    def air_temperature_k(self, state: Sequence[float]) -> float:
        """Temperature of the bellow air, T_g = P / (rho R), in K."""
        pressure_pa, _, density, _ = self._air(SCALAR_OPS, state)
        return pressure_pa / (density * self.parameters.gas_constant_j_kg_k)

    def valve_mass_flow_kg_s(self, state: Sequence[float]) -> float:
        """Net mass flow through the valve into the bellow, kg/s (= d air_mass_kg / dt)."""
        pressure_pa, _, density, _ = self._air(SCALAR_OPS, state)
        return self._flow(SCALAR_OPS, state[5], pressure_pa, density)

    def sensor_values(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """True (body height m, wheel height m, GAUGE bellow pressure P - P_atm in Pa)."""
        gauge_pa = self.pressure_pa(state) - self.parameters.atmospheric_pressure_pa
        return (state[0], state[2], gauge_pa)

    def bellow_pressure_deviation_pa(self, t_s: float, state: Sequence[float]) -> float:
        """P - P_static(m_s(t)) in Pa: the paper controllers' "bellow pressure" (truth)."""
        return self.pressure_pa(state) - self.static_pressure_pa(self.mass.mass_kg(t_s))

    def outputs(self, t_s: float, state: Sequence[float]) -> PlantOutputs:
        """Derived quantities of ``state`` at ``t_s`` (see :class:`PlantOutputs`).

        ``tire_force_n`` is the contact force of the road on the tire (>= 0, 0 when lifted);
        ``bellow_force_n`` is (P - P_atm) A(h); ``x5_m_s2`` is the bellow force beyond the one
        that holds m_s(t) at rest, (F_b - (m_s g - F_0)) / m_s, the physical counterpart of the
        paper's A P_as / m_s. ``relative_tire_force`` is the dynamic tire force in the paper's
        sign (positive when the tire unloads) over the static load,
        ((m_s + m_u) g - F_t) / ((m_s + m_u) g): 1 when the wheel lifts off, as in eq. (16)
        of the paper plant.
        """
        return outputs_at(self, t_s, state)

    def derived(
        self,
        ops: MathOps,
        state: Sequence[Any],
        road_height_m: Any,
        road_velocity_m_s: Any,
        sprung_mass_kg: Any,
    ) -> tuple[Any, ...]:
        """The :class:`PlantOutputs` after the mass and the road height, in field order (see
        :meth:`outputs`), with the functions of time given as inputs (floats or traced
        symbols)."""
        p = self.parameters
        suspension_n, tire_n, bellow_n, _, _, _ = self._forces(
            ops, state, road_height_m, road_velocity_m_s
        )
        static_load_n = (sprung_mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2
        static_bellow_n = sprung_mass_kg * p.gravity_m_s2 - p.spring_force_at_ride_height_n
        return (
            suspension_n / sprung_mass_kg - p.gravity_m_s2,
            (tire_n - suspension_n) / p.unsprung_mass_kg - p.gravity_m_s2,
            tire_n,
            bellow_n,
            (bellow_n - static_bellow_n) / sprung_mass_kg,
            (state[0] - state[2]) / p.rattle_space_m,
            (static_load_n - tire_n) / static_load_n,
            tire_n <= 0.0,
        )
