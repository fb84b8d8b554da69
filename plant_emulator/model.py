"""The pneumatic quarter-car model of the paper, eqs. (1)-(11), as a pure function.

State vector (SI), in this order::

    0 body_height_m        z_s = x1
    1 body_velocity_m_s    z_s' = x2
    2 wheel_height_m       z_u = x3
    3 wheel_velocity_m_s   z_u' = x4
    4 bellow_pressure_pa   P_as (gauge deviation from the static pressure, as in the paper)

The bellow pressure is integrated (eq. 8, plus the modelling error p(t) of eq. 11 mapped to the
pressure); the controller's x5 = A_as P_as / m_s(t) is derived from it, never integrated. The
pneumatic stiffness k_a acts on both masses as the disturbance d(t) of eq. (10).

Tire lift-off (a departure from eq. 2): the states are deviations from the static equilibrium,
so the tire force F_t = k_t (z_u - z_r) + c_t (z_u' - z_r') is the *dynamic* force, and the
contact force is (m_s + m_u) g - F_t. A tire can only push: when F_t reaches the static load,
the wheel leaves the road and F_t stays at the static load (zero contact force; the wheel feels
its weight and falls back). Eq. (2) sets F_t to 0 instead, which in these deviation coordinates
removes the load at lift-off and pushes the wheel up: after any lift-off the quarter car would
float away (measured: every controller and passive "diverge" on an 8 cm x 2 m bump at 20 m/s).

One right-hand side. :meth:`QuarterCar.rhs` is written once against an injectable math
namespace (:mod:`plant_emulator.ops`, as the physical plant is): floats with
:data:`~plant_emulator.ops.SCALAR_OPS` or CasADi symbols with
:func:`~plant_emulator.ops.casadi_ops` (the comfort bound's optimal control problem). The
functions of time, the road z_r(t), z_r'(t), the load m_s(t) and the modelling error p(t), are
evaluated outside and enter as inputs; :meth:`QuarterCar.derivative` does that for the
integrator. The lift-off rule is a saturation, F_t = fmin(F_t, (m_s + m_u) g), and the bellow
height floor a ``fmax``. Symbolically::

    x = casadi.SX.sym("x", 5); w = casadi.SX.sym("w", 5)   # u, z_r, z_r', m_s, p
    f = casadi.Function("f", [x, w], [casadi.vertcat(*car.rhs(casadi_ops(), [x[i] for i in
                        range(5)], w[0], w[1], w[2], w[3], w[4]))])
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from plant_emulator.codegen import TRACING_OPS, compile_period
from plant_emulator.compiled_periods import compiled_period
from plant_emulator.ops import SCALAR_OPS, MathOps
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import MassProfile
from plant_emulator.road import RoadProfile

State = tuple[float, float, float, float, float]

STATE_NAMES: tuple[str, ...] = (
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
)


@dataclass(frozen=True)
class PlantOutputs:
    """Derived quantities of one state, all SI.

    ``x5_m_s2`` is A_as P_as / m_s(t); ``relative_suspension_deflection`` is (z_s - z_u)/z_R
    (eq. 15) and ``relative_tire_force`` is F_t / ((m_s + m_u) g) (eq. 16).
    """

    sprung_mass_kg: float
    road_height_m: float
    body_acceleration_m_s2: float
    wheel_acceleration_m_s2: float
    tire_force_n: float
    bellow_force_n: float
    x5_m_s2: float
    relative_suspension_deflection: float
    relative_tire_force: float
    wheel_lifted: bool


def outputs_at(plant: Any, t_s: float, state: Sequence[float]) -> PlantOutputs:
    """``plant.outputs(t_s, state)`` of either plant: its mass and road height at ``t_s``, then
    its ``derived(ops, state, road height, road velocity, mass)`` on floats."""
    mass_kg = plant.mass.mass_kg(t_s)
    road_m = plant.road.height_m(t_s)
    return PlantOutputs(mass_kg, road_m, *plant.derived(
        SCALAR_OPS, state, road_m, plant.road.velocity_m_s(t_s), mass_kg))


class QuarterCar:
    """The plant: parameters plus road and load profiles; ``derivative`` is pure in (t, x, u).

    Besides the ODE it implements the stepper's plant interface
    (:class:`plant_emulator.plants.SteppedPlant`): its state already *is* the controllers'
    design-model state, so :meth:`design_state` and :meth:`initial_state` return it unchanged;
    it records no extra columns; its sensors are exact (the codec quantises on the wire), and
    its gauge pressure on the wire is P_as itself: a deviation model without gravity has no
    static pressure to add (the paper's "bellow pressure" is measured from the static one).
    """

    model: str = "paper"
    state_names: tuple[str, ...] = STATE_NAMES
    runaway_limits: tuple[float, ...] = (1.0, 50.0, 1.0, 50.0, 1e8)
    """A state beyond these magnitudes counts as divergence (m, m/s, m, m/s, Pa)."""
    extra_columns: tuple[str, ...] = ()
    """Recorded columns besides :data:`plant_emulator.stepper.PLANT_COLUMNS`: none."""
    design_state_is_state: bool = True
    """The state is the controllers' design-model state (:meth:`design_state`)."""

    def __init__(self, parameters: PlantParameters, road: RoadProfile, mass: MassProfile) -> None:
        self.parameters = parameters
        self.road = road
        self.mass = mass
        p = parameters
        self._gamma_r_t = p.polytropic_index * p.gas_constant_j_kg_k * p.air_temperature_k
        self._inv_r_t = 1.0 / (p.gas_constant_j_kg_k * p.air_temperature_k)
        self._spring_n_m = p.suspension_stiffness_n_m + p.pneumatic_stiffness_n_m

    # -- the ODE, for any ops ------------------------------------------------------------------

    def forces(
        self,
        ops: MathOps,
        state: Sequence[Any],
        road_height_m: Any,
        road_velocity_m_s: Any,
        sprung_mass_kg: Any,
    ) -> tuple[Any, Any, Any]:
        """(suspension force on the body, tire force on the wheel, bellow force) in N.

        The tire force is the dynamic force k_t (z_u - z_r) + c_t (z_u' - z_r') saturated at the
        static load (m_s + m_u) g: a lifted wheel carries its weight, no more.
        """
        p = self.parameters
        z_s, v_s, z_u, v_u, pressure_pa = state
        suspension_n = self._spring_n_m * (z_s - z_u) + p.suspension_damping_n_s_m * (v_s - v_u)
        tire_n = p.tire_stiffness_n_m * (z_u - road_height_m) + p.tire_damping_n_s_m * (
            v_u - road_velocity_m_s
        )
        static_load_n = (sprung_mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2
        return suspension_n, ops.fmin(tire_n, static_load_n), p.bellow_area_m2 * pressure_pa

    def rhs(
        self,
        ops: MathOps,
        state: Sequence[Any],
        valve_voltage_v: Any,
        road_height_m: Any,
        road_velocity_m_s: Any,
        sprung_mass_kg: Any,
        modelling_error_m_s3: Any,
    ) -> tuple[Any, Any, Any, Any, Any]:
        """State derivative with the functions of time given as inputs (floats or symbols):
        z_r (m), z_r' (m/s), m_s (kg) and the modelling error p (m/s^3) of eq. (11)."""
        p = self.parameters
        z_s, v_s, z_u, v_u, pressure_pa = state
        suspension_n, tire_n, bellow_n = self.forces(
            ops, state, road_height_m, road_velocity_m_s, sprung_mass_kg
        )
        height_m = ops.fmax(p.bellow_initial_height_m + z_s - z_u, p.minimum_bellow_height_m)
        pressure_rate = (
            self._gamma_r_t
            / (p.bellow_area_m2 * height_m)
            * (
                p.valve_flow_gain_kg_s_v * valve_voltage_v
                - pressure_pa * p.bellow_area_m2 * (v_s - v_u) * self._inv_r_t
            )
        ) + sprung_mass_kg * modelling_error_m_s3 / p.bellow_area_m2
        return (
            v_s,
            (bellow_n - suspension_n) / sprung_mass_kg,
            v_u,
            (suspension_n - bellow_n - tire_n) / p.unsprung_mass_kg,
            pressure_rate,
        )

    # -- numerically, in time ------------------------------------------------------------------

    def modelling_error_m_s3(self, t_s: float) -> float:
        """p(t) = a sin(w t) of eq. (11) in m/s^3 (mapped to the pressure by m_s / A_as)."""
        p = self.parameters
        return p.modelling_error_amplitude_m_s3 * math.sin(p.modelling_error_frequency_rad_s * t_s)

    def derivative(self, t_s: float, state: Sequence[float], valve_voltage_v: float) -> State:
        """Time derivative of ``state`` at ``t_s`` under the valve command ``valve_voltage_v``."""
        p = self.parameters
        return self.rhs(
            SCALAR_OPS,
            state,
            valve_voltage_v,
            self.road.height_m(t_s),
            self.road.velocity_m_s(t_s),
            self.mass.mass_kg(t_s),
            p.modelling_error_amplitude_m_s3 * math.sin(p.modelling_error_frequency_rad_s * t_s),
        )

    # -- the stepper's plant interface --------------------------------------------------------

    def initial_state(self, design_state: Sequence[float]) -> State:
        """The integrated state for the scenario's initial (design-model) state: itself."""
        return tuple(design_state)  # type: ignore[return-value]

    def design_state(self, t_s: float, state: Sequence[float]) -> State:
        """The controllers' design-model state (z_s, z_s', z_u, z_u', P_as): the state."""
        return state

    def extra_values(self, t_s: float, state: Sequence[float]) -> tuple[float, ...]:
        """Values of :attr:`extra_columns` (none)."""
        return ()

    def sensor_values(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """True (body height m, wheel height m, bellow gauge pressure Pa): the gauge pressure of
        this deviation model is P_as (its static pressure is 0 by construction)."""
        return state[0], state[2], state[4]

    def sensor_reading(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """What the corner's sensors read at ``t_s``: exactly :meth:`sensor_values`."""
        return state[0], state[2], state[4]

    def outputs(self, t_s: float, state: Sequence[float]) -> PlantOutputs:
        """Derived quantities (accelerations, tire force, RSD, RTF, x5) of ``state`` at ``t_s``."""
        return outputs_at(self, t_s, state)

    def derived(
        self,
        ops: MathOps,
        state: Sequence[Any],
        road_height_m: Any,
        road_velocity_m_s: Any,
        sprung_mass_kg: Any,
    ) -> tuple[Any, ...]:
        """The :class:`PlantOutputs` after the mass and the road height, in field order, with the
        functions of time given as inputs (floats or traced symbols)."""
        p = self.parameters
        suspension_n, tire_n, bellow_n = self.forces(
            ops, state, road_height_m, road_velocity_m_s, sprung_mass_kg
        )
        static_load_n = (sprung_mass_kg + p.unsprung_mass_kg) * p.gravity_m_s2
        tire_raw = p.tire_stiffness_n_m * (state[2] - road_height_m)
        tire_raw = tire_raw + p.tire_damping_n_s_m * (state[3] - road_velocity_m_s)
        return (
            (bellow_n - suspension_n) / sprung_mass_kg,
            (suspension_n - bellow_n - tire_n) / p.unsprung_mass_kg,
            tire_n,
            bellow_n,
            bellow_n / sprung_mass_kg,
            (state[0] - state[2]) / p.rattle_space_m,
            tire_n / static_load_n,
            tire_raw >= static_load_n,
        )

    # -- the compiled period (the stepper's fast path) ----------------------------------------

    def period_function(self, period_s: float, substeps: int) -> Callable[..., tuple[float, ...]]:
        """``f(t_s, x0, .., x4, u)`` -> (the state after ``rk4_hold`` over ``period_s`` in
        ``substeps`` substeps, then the row at ``t_s`` between its time and its voltage: the
        state itself, road height, mass, body acceleration, RSD and RTF): :meth:`derivative`,
        ``rk4_hold`` and :meth:`outputs` traced once into one function
        (:mod:`plant_emulator.codegen`), bit-for-bit equal to calling them; compiled to C
        where the build has it (:mod:`plant_emulator.compiled_periods`)."""
        compiled = compiled_period(self, period_s, substeps)
        if compiled is not None:
            return compiled
        return compile_period(self, "paper_period", period_s, substeps, *self.period_equations())

    def symbolic_twin(self, parameters: Any) -> QuarterCar:
        """The same plant (road and load included) with ``parameters`` standing for its
        :class:`PlantParameters` (traced symbols: :mod:`plant_emulator.compiled_periods`)."""
        return QuarterCar(parameters, self.road, self.mass)

    def period_equations(self) -> tuple[Callable[..., tuple[Any, ...]],
                                        Callable[..., tuple[Any, ...]]]:
        """The ``rhs`` and ``row`` that :func:`~plant_emulator.codegen.trace_period` traces."""
        p = self.parameters

        def rhs(t: Any, x: Sequence[Any], u: Any, road_m: Any, road_velocity_m_s: Any,
                mass_kg: Any) -> tuple[Any, ...]:
            # What derivative() adds: the modelling error, a function of time.
            return self.rhs(TRACING_OPS, x, u, road_m, road_velocity_m_s, mass_kg,
                            p.modelling_error_amplitude_m_s3
                            * TRACING_OPS.sin(p.modelling_error_frequency_rad_s * t))

        def row(state: Sequence[Any], road_m: Any, road_velocity_m_s: Any,
                mass_kg: Any) -> tuple[Any, ...]:
            derived = self.derived(TRACING_OPS, state, road_m, road_velocity_m_s, mass_kg)
            return (*state, road_m, mass_kg, derived[0], derived[5], derived[6])

        return rhs, row
