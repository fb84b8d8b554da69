"""Plants the comfort bound can optimise: an ``ops``-generic right-hand side plus what the cost
and the constraints need, with the functions of time evaluated numerically.

A plant object for :func:`pneusus_hil.bound.problem.solve_bound` implements
:class:`OptimisablePlant`: its right-hand side :meth:`~OptimisablePlant.rhs` is written once
against an injectable math namespace (:mod:`plant_emulator.ops`) and takes the road, the load
and any other function of time as a tuple of *exogenous inputs*, which
:meth:`~OptimisablePlant.exogenous_inputs` evaluates numerically at a time. The optimal control
problem evaluates them on the plant stepper's own RK4 stage times and passes them to the NLP as
parameters, so the symbolic interval map is the emulator's, sample for sample.

Adapters:

* :class:`PaperPlantModel`: the paper plant :class:`plant_emulator.model.QuarterCar` (what the
  scenarios run today); inputs (z_r m, z_r' m/s, m_s kg, p m/s^3).
* :class:`PhysicalPlantModel`: the physical corner
  :class:`plant_emulator.physical.PhysicalQuarterCar` (not selectable from scenarios yet);
  inputs (z_r m, z_r' m/s, m_s kg).
* :class:`LinearisedPlantModel`: any of them linearised at an operating point (the bound's
  check against an independently computed LQ optimum).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from plant_emulator.model import QuarterCar
from plant_emulator.ops import SCALAR_OPS, MathOps, casadi_ops
from plant_emulator.physical import PhysicalQuarterCar


@dataclass(frozen=True)
class PathLimit:
    """A box on a state-dependent quantity at every sampled node k >= 1 (k = 0 is given).

    Attributes:
        name: what it limits (messages, statistics).
        lower, upper: the allowed range, in the quantity's unit (SI).
        description: one line with its unit and why.
    """

    name: str
    lower: float
    upper: float
    description: str


class OptimisablePlant(Protocol):
    """What the comfort bound needs of a plant (states in SI, see :attr:`state_names`)."""

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]

    def cache_key(self) -> str:
        """Identifies the symbolic right-hand side (equal keys: equal equations and constants)."""
        ...

    def exogenous_inputs(self, t_s: float) -> tuple[float, ...]:
        """The functions of time the right-hand side needs at ``t_s``, in :attr:`input_names`
        order (SI), evaluated numerically."""
        ...

    def rhs(self, ops: MathOps, state: Sequence[Any], valve_voltage_v: Any,
            inputs: Sequence[Any]) -> tuple[Any, ...]:
        """State derivative (SI per second) for floats or symbols."""
        ...

    def body_acceleration_m_s2(self, ops: MathOps, state: Sequence[Any],
                               inputs: Sequence[Any]) -> Any:
        """Body acceleration in m/s^2 as the plant stepper records it."""
        ...

    def relative_suspension_deflection(self, ops: MathOps, state: Sequence[Any]) -> Any:
        """RSD = (z_s - z_u) / z_R (-)."""
        ...

    def unsaturated_relative_tire_force(self, ops: MathOps, state: Sequence[Any],
                                        inputs: Sequence[Any]) -> Any:
        """Dynamic tire load over the static load, before any lift-off saturation (-): > 1
        means the wheel leaves the road."""
        ...

    def physical_limits(self) -> tuple[PathLimit, ...]:
        """Boxes that keep the iterates where the model means something (always imposed)."""
        ...

    def scale_floors(self) -> tuple[float, ...]:
        """Smallest scale per state (SI) for the NLP's variable scaling."""
        ...

    def path_values(self, ops: MathOps, state: Sequence[Any]) -> tuple[Any, ...]:
        """The quantities :meth:`physical_limits` limits, in that order."""
        ...


class PaperPlantModel:
    """The paper plant (eqs. 1-11, :class:`~plant_emulator.model.QuarterCar`) for the bound.

    Inputs are z_r (m), z_r' (m/s), m_s (kg) and the modelling error p (m/s^3). Physical limits
    (always imposed, inactive on every controller run we have): the bellow height stays within
    half and one and a half times its design height, |z_s - z_u| <= z_as0 / 2 (0.09 m; beyond
    that the constant-area bellow of eq. 6 means nothing and the height floor of the model is
    near), and the bellow pressure deviation stays within +-1 MPa (10 bar, more than any air
    spring swings; the scenario files allow -0.5..1 MPa as a start value).
    """

    state_names: tuple[str, ...] = QuarterCar.state_names
    input_names: tuple[str, ...] = (
        "road_height_m", "road_velocity_m_s", "sprung_mass_kg", "modelling_error_m_s3"
    )
    PRESSURE_LIMIT_PA = 1e6

    def __init__(self, car: QuarterCar) -> None:
        self.car = car

    def cache_key(self) -> str:
        return f"paper:{self.car.parameters!r}"

    def exogenous_inputs(self, t_s: float) -> tuple[float, ...]:
        car = self.car
        return (car.road.height_m(t_s), car.road.velocity_m_s(t_s), car.mass.mass_kg(t_s),
                car.modelling_error_m_s3(t_s))

    def rhs(self, ops: MathOps, state: Sequence[Any], valve_voltage_v: Any,
            inputs: Sequence[Any]) -> tuple[Any, ...]:
        return self.car.rhs(ops, state, valve_voltage_v, *inputs)

    def body_acceleration_m_s2(self, ops: MathOps, state: Sequence[Any],
                               inputs: Sequence[Any]) -> Any:
        suspension_n, _, bellow_n = self.car.forces(ops, state, inputs[0], inputs[1], inputs[2])
        return (bellow_n - suspension_n) / inputs[2]

    def relative_suspension_deflection(self, ops: MathOps, state: Sequence[Any]) -> Any:
        return (state[0] - state[2]) / self.car.parameters.rattle_space_m

    def unsaturated_relative_tire_force(self, ops: MathOps, state: Sequence[Any],
                                        inputs: Sequence[Any]) -> Any:
        p = self.car.parameters
        tire_n = p.tire_stiffness_n_m * (state[2] - inputs[0]) + p.tire_damping_n_s_m * (
            state[3] - inputs[1])
        return tire_n / ((inputs[2] + p.unsprung_mass_kg) * p.gravity_m_s2)

    def physical_limits(self) -> tuple[PathLimit, ...]:
        z_as0 = self.car.parameters.bellow_initial_height_m
        return (
            PathLimit("suspension_deflection_m", -0.5 * z_as0, 0.5 * z_as0,
                      "z_s - z_u in m: the bellow height within 0.5..1.5 z_as0"),
            PathLimit("bellow_pressure_pa", -self.PRESSURE_LIMIT_PA, self.PRESSURE_LIMIT_PA,
                      "bellow pressure deviation in Pa: within +-10 bar"),
        )

    def path_values(self, ops: MathOps, state: Sequence[Any]) -> tuple[Any, ...]:
        """The quantities of :meth:`physical_limits`, in that order."""
        return (state[0] - state[2], state[4])

    def scale_floors(self) -> tuple[float, ...]:
        return (1e-3, 1e-2, 1e-3, 1e-2, 1e2)


class PhysicalPlantModel:
    """The physical corner (:class:`~plant_emulator.physical.PhysicalQuarterCar`) for the bound.

    Inputs are z_r (m), z_r' (m/s) and m_s (kg). The valve command is clamped inside the model
    (spool target), the stops are part of the suspension force. Physical limits: the air mass
    stays positive (at least 1 % of the rest state's) and the absolute bellow pressure between
    the atmosphere and the supply is implied by the valve; the bellow height stays above its
    floor (deflection above -(z_as0 - 2 h_min)).
    """

    input_names: tuple[str, ...] = ("road_height_m", "road_velocity_m_s", "sprung_mass_kg")

    def __init__(self, car: PhysicalQuarterCar) -> None:
        self.car = car
        self.state_names = car.state_names
        self._rest = car.static_state(car.reference_mass_kg)

    def cache_key(self) -> str:
        return f"physical:{self.car.parameters!r}:{self.car.reference_mass_kg!r}"

    def exogenous_inputs(self, t_s: float) -> tuple[float, ...]:
        car = self.car
        return (car.road.height_m(t_s), car.road.velocity_m_s(t_s), car.mass.mass_kg(t_s))

    def rhs(self, ops: MathOps, state: Sequence[Any], valve_voltage_v: Any,
            inputs: Sequence[Any]) -> tuple[Any, ...]:
        return self.car.rhs(ops, state, valve_voltage_v, *inputs)

    def body_acceleration_m_s2(self, ops: MathOps, state: Sequence[Any],
                               inputs: Sequence[Any]) -> Any:
        return self.rhs(ops, state, 0.0, inputs)[1]

    def relative_suspension_deflection(self, ops: MathOps, state: Sequence[Any]) -> Any:
        return (state[0] - state[2]) / self.car.parameters.rattle_space_m

    def unsaturated_relative_tire_force(self, ops: MathOps, state: Sequence[Any],
                                        inputs: Sequence[Any]) -> Any:
        p = self.car.parameters
        compression_m = self.car.static_tire_compression_m + inputs[0] - state[2]
        push_n = p.tire_stiffness_n_m * compression_m + p.tire_damping_n_s_m * (
            inputs[1] - state[3])
        static_n = (inputs[2] + p.unsprung_mass_kg) * p.gravity_m_s2
        return (static_n - push_n) / static_n

    def physical_limits(self) -> tuple[PathLimit, ...]:
        p = self.car.parameters
        return (
            PathLimit("suspension_deflection_m",
                      -(p.bellow_initial_height_m - 2.0 * p.minimum_bellow_height_m), math.inf,
                      "z_s - z_u in m: the bellow height above twice its floor"),
            PathLimit("air_mass_kg", 0.01 * self._rest[4], math.inf,
                      "air in the bellow in kg: at least 1 % of the rest state's"),
        )

    def path_values(self, ops: MathOps, state: Sequence[Any]) -> tuple[Any, ...]:
        return (state[0] - state[2], state[4])

    def scale_floors(self) -> tuple[float, ...]:
        rest = self._rest
        return (1e-3, 1e-2, 1e-3, 1e-2, abs(rest[4]) or 1e-3, 1.0, abs(rest[6]) or 1.0)


class LinearisedPlantModel:
    """``plant`` linearised at (x_op, u_op, w_op): x' = f_op + A dx + B du + E dw.

    The Jacobians are exact (CasADi). Everything else (inputs, limits, RSD) is the wrapped
    plant's; the body acceleration is linearised too. Used to check the bound against a linear
    quadratic optimum computed independently.
    """

    def __init__(self, plant: PaperPlantModel | PhysicalPlantModel,
                 operating_state: Sequence[float], operating_voltage_v: float,
                 operating_inputs: Sequence[float]) -> None:
        import casadi

        self.plant = plant
        self.state_names = plant.state_names
        self.input_names = plant.input_names
        n, m = len(plant.state_names), len(plant.input_names)
        ops = casadi_ops()
        x = casadi.SX.sym("x", n)
        u = casadi.SX.sym("u")
        w = casadi.SX.sym("w", m)
        xs = [x[i] for i in range(n)]
        ws = [w[i] for i in range(m)]
        rhs = casadi.vertcat(*plant.rhs(ops, xs, u, ws))
        acceleration = plant.body_acceleration_m_s2(ops, xs, ws)
        point = (np.asarray(operating_state, float), float(operating_voltage_v),
                 np.asarray(operating_inputs, float))
        jacobians = casadi.Function("jacobians", [x, u, w], [
            rhs, casadi.jacobian(rhs, x), casadi.jacobian(rhs, u), casadi.jacobian(rhs, w),
            acceleration, casadi.jacobian(acceleration, x), casadi.jacobian(acceleration, w)])
        values = [np.array(v, dtype=float) for v in jacobians(*point)]
        self.x_op, self.u_op, self.w_op = point
        self.f_op = values[0].ravel()
        self.a_matrix, self.b_vector, self.e_matrix = values[1], values[2].ravel(), values[3]
        self.a_op = float(values[4].item())
        self.c_acceleration, self.e_acceleration = values[5].ravel(), values[6].ravel()

    def cache_key(self) -> str:
        return "linear:" + ",".join(
            repr(float(v)) for v in np.concatenate([
                self.f_op, self.a_matrix.ravel(), self.b_vector, self.e_matrix.ravel()]))

    def exogenous_inputs(self, t_s: float) -> tuple[float, ...]:
        return self.plant.exogenous_inputs(t_s)

    def _affine(self, offset: float, row_x: np.ndarray, row_u: float, row_w: np.ndarray,
                state: Sequence[Any], voltage: Any, inputs: Sequence[Any]) -> Any:
        value: Any = offset
        for a, x, x0 in zip(row_x, state, self.x_op, strict=True):
            if a != 0.0:
                value = value + a * (x - x0)
        if row_u != 0.0:
            value = value + row_u * (voltage - self.u_op)
        for e, w, w0 in zip(row_w, inputs, self.w_op, strict=True):
            if e != 0.0:
                value = value + e * (w - w0)
        return value

    def rhs(self, ops: MathOps, state: Sequence[Any], valve_voltage_v: Any,
            inputs: Sequence[Any]) -> tuple[Any, ...]:
        return tuple(
            self._affine(self.f_op[i], self.a_matrix[i], self.b_vector[i], self.e_matrix[i],
                         state, valve_voltage_v, inputs)
            for i in range(len(self.state_names)))

    def body_acceleration_m_s2(self, ops: MathOps, state: Sequence[Any],
                               inputs: Sequence[Any]) -> Any:
        return self._affine(self.a_op, self.c_acceleration, 0.0, self.e_acceleration, state, 0.0,
                            inputs)

    def relative_suspension_deflection(self, ops: MathOps, state: Sequence[Any]) -> Any:
        return self.plant.relative_suspension_deflection(ops, state)

    def unsaturated_relative_tire_force(self, ops: MathOps, state: Sequence[Any],
                                        inputs: Sequence[Any]) -> Any:
        return self.plant.unsaturated_relative_tire_force(ops, state, inputs)

    def physical_limits(self) -> tuple[PathLimit, ...]:
        return ()

    def path_values(self, ops: MathOps, state: Sequence[Any]) -> tuple[Any, ...]:
        return ()

    def scale_floors(self) -> tuple[float, ...]:
        return self.plant.scale_floors()

    def derivative(self, t_s: float, state: Sequence[float],
                   valve_voltage_v: float) -> tuple[float, ...]:
        """Numerical derivative at ``t_s`` (for replaying a command through ``rk4_hold``)."""
        return self.rhs(SCALAR_OPS, state, valve_voltage_v, self.exogenous_inputs(t_s))


def optimisable_plant(car: QuarterCar | PhysicalQuarterCar) -> PaperPlantModel | PhysicalPlantModel:
    """The adapter of a plant object (paper or physical)."""
    if isinstance(car, QuarterCar):
        return PaperPlantModel(car)
    if isinstance(car, PhysicalQuarterCar):
        return PhysicalPlantModel(car)
    raise TypeError(f"no comfort-bound adapter for a {type(car).__name__}")
