"""The comfort bound's optimal control problem: direct multiple shooting on the plant stepper's
own discretisation, solved by IPOPT through CasADi.

Formulation (control period T = 1 / rate, N = round(duration / T) intervals, nodes k = 0..N at
t_k = k T, as :class:`plant_emulator.stepper.PlantStepper` records them)::

    minimise   J = 1/(N+1) sum_{k=0..N} y_k^2  +  (a_ref / r_ref)^2 1/(N-1) sum_{k=0..N-2}
                   ((u_{k+1} - u_k) / T)^2
    over       u_0..u_{N-1} (V), x_1..x_N (plant states), z_1..z_N (weighting-filter states)
    subject to x_{k+1} = F(x_k, u_k, w_k)           the emulator's step: RK4 with the
                                                    stepper's substeps under a held u_k
               z_{k+1} = A_w z_k + B_w a_k,  y_k = C_w z_k + D_w a_k
                                                    Wk (or W(s)) as linear states
               a_k = body acceleration of x_k at t_k (linear in x_k for the paper plant)
               x_0 = the scenario's initial state,  z_0 = 0
               |u_k| <= u_B
               the plant's physical limits at k >= 1 (paper plant: |z_s - z_u| <= z_as0 / 2,
               |P| <= 1 MPa; they keep the iterates physical and are inactive on controller runs)
               optional: |RSD_k| <= 1 for t_k >= rsd_skip (0.1 s, as the KPI
               max_abs_rsd_after_skip), |RTF_k| <= 1 at k >= 1 with the unsaturated tire force
               (the wheel keeps contact, its dynamic load stays below the static one)

* F is built by calling the emulator's own :func:`plant_emulator.integrator.rk4_hold` on the
  plant's ``ops``-generic right-hand side with CasADi symbols; the functions of time (road, load,
  p(t)) are evaluated numerically at the stepper's stage times of every interval (recorded by
  running ``rk4_hold`` itself) and enter as NLP parameters w_k. So F is the stepper's map, and
  the optimal u replayed through the stepper reproduces the optimiser's states.
* (A_w, B_w, C_w, D_w) is the first-order-hold discretisation ``cont2discrete(method="foh")`` of
  the continuous weighting at the control rate, the state space that
  :meth:`pneusus_hil.analysis.weighting.ContinuousWeighting.discrete_sos` factors into the
  KPI's sections; started at rest with the input zero one sample before the first (z_0 = 0), its
  output equals the KPI's ``sosfilt`` sample for sample, so sqrt(mean y^2) is the KPI
  ``rms_acceleration_iso_wk_m_s2`` of the run.
* The command-rate penalty is small and documented: by default a command rate of 1000 V/s costs
  as much as 0.01 m/s^2 of weighted RMS acceleration (``rate_penalty_*``). It regularises the
  command between samples where the comfort cost is flat; at the optimum it is reported as its
  share of J (typically well below 1 %).
* Scaling: states by their largest magnitude on the warm start (floored per state), filter
  states likewise, u by u_B, J by the warm start's mean y^2; the defect constraints are scaled
  like their states.
* Warm start: a run of a controller on the same scenario and rate (its u and states, its filter
  states by simulation). IPOPT is a local method and the plant is nonlinear (bellow volume and
  volume-change term, tire lift-off as an ``fmin``), so the result is a local optimum: the best
  ride found with full preview of road and load, an estimate of the limit, not a proof.

Speed: the interval map F and its derivatives are compiled to C once per process and plant
(CasADi JIT, ``-O0``: a few seconds) when a C compiler is available; otherwise CasADi's virtual
machine evaluates them (slower, same result).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal

from plant_emulator.integrator import rk4_hold
from plant_emulator.ops import SCALAR_OPS, casadi_ops
from pneusus_hil.analysis.weighting import WEIGHTINGS
from pneusus_hil.bound.plant import OptimisablePlant

Report = Callable[[str], None]

TIME_LIMIT_STATUSES = ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded")


class BoundError(Exception):
    """The optimal control problem gave no bound (solver failure, time limit, inconsistency).

    The message is one line, fit for a user.
    """


@dataclass(frozen=True)
class BoundSettings:
    """What the bound optimises and how (SI).

    Attributes:
        weighting: comfort weighting of the cost, ``"iso_wk"`` (the KPI) or ``"paper_w"``.
        rate_penalty_acceleration_m_s2, rate_penalty_rate_v_s: the command-rate penalty: a
            command rate of ``rate_penalty_rate_v_s`` costs as much as a weighted RMS
            acceleration of ``rate_penalty_acceleration_m_s2`` (0.01 m/s^2 at 1000 V/s).
        constrain_rsd: impose |RSD| <= 1 from ``rsd_skip_s`` on.
        constrain_rtf: impose |RTF| <= 1 (unsaturated tire force) at every node k >= 1.
        rsd_skip_s: start of the RSD constraint in s (the KPI's skip).
        time_limit_s: IPOPT's wall-time limit in s (a run that hits it gives no bound).
        max_iterations: IPOPT's iteration limit.
        tolerance: IPOPT's ``tol``.
        compile: ``"auto"`` (JIT-compile the interval map if a C compiler works), ``"yes"``,
            ``"no"``.
    """

    weighting: str = "iso_wk"
    rate_penalty_acceleration_m_s2: float = 0.01
    rate_penalty_rate_v_s: float = 1000.0
    constrain_rsd: bool = False
    constrain_rtf: bool = False
    rsd_skip_s: float = 0.1
    time_limit_s: float = 300.0
    max_iterations: int = 500
    tolerance: float = 1e-8
    compile: str = "auto"

    def __post_init__(self) -> None:
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"the weighting must be one of {', '.join(WEIGHTINGS)}, "
                             f"not {self.weighting!r}")
        if self.compile not in ("auto", "yes", "no"):
            raise ValueError(f"compile must be auto, yes or no, not {self.compile!r}")
        for name in ("rate_penalty_acceleration_m_s2", "rate_penalty_rate_v_s", "time_limit_s",
                     "tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, not {value!r}")
        if self.rate_penalty_rate_v_s == 0.0 or self.time_limit_s == 0.0:
            raise ValueError("the rate-penalty rate and the time limit must be positive")

    @property
    def rate_weight_s2(self) -> float:
        """(a_ref / r_ref)^2, the weight on mean((du/dt)^2), in (m/s^2)^2 / (V/s)^2."""
        return (self.rate_penalty_acceleration_m_s2 / self.rate_penalty_rate_v_s) ** 2


@dataclass(frozen=True)
class WarmStart:
    """An initial guess: a run on the same grid (SI).

    Attributes:
        source: where it comes from (a controller's name).
        voltage_v: u_0..u_{N-1} (or N+1 values; the last is ignored), V.
        states: plant states at the nodes, shape (n_states, N + 1).
    """

    source: str
    voltage_v: np.ndarray
    states: np.ndarray


@dataclass
class SolverStatistics:
    """How the solve went.

    Attributes:
        status: IPOPT's return status (``Solve_Succeeded``, ...).
        success: CasADi's success flag (succeeded or solved to an acceptable level).
        iterations: IPOPT iterations.
        solve_wall_time_s: IPOPT's wall time in s.
        build_wall_time_s: building the NLP (and compiling the interval map) in s.
        compiled: whether the interval map ran as compiled C.
        variables, equality_constraints, inequality_constraints: problem size.
    """

    status: str
    success: bool
    iterations: int
    solve_wall_time_s: float
    build_wall_time_s: float
    compiled: bool
    variables: int
    equality_constraints: int
    inequality_constraints: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class BoundSolution:
    """The optimiser's answer on the grid (SI).

    Attributes:
        time_s: t_k, N + 1 values.
        voltage_v: the optimal command, N + 1 values (u_N = u_{N-1}: it acts after the run).
        states: plant states at the nodes, (n_states, N + 1).
        body_acceleration_m_s2: a_k at the nodes.
        weighted_acceleration_m_s2: y_k.
        weighted_rms_m_s2: sqrt(mean y^2), the optimiser's comfort value.
        warm_start_weighted_rms_m_s2: the same of the warm start (by the same formulas).
        objective: J at the optimum, (m/s^2)^2.
        rate_penalty_share: the rate penalty's share of J at the optimum.
        statistics: solver statistics.
        active_limits: per limit name, the number of nodes within 1e-6 of a bound.
    """

    time_s: np.ndarray
    voltage_v: np.ndarray
    states: np.ndarray
    body_acceleration_m_s2: np.ndarray
    weighted_acceleration_m_s2: np.ndarray
    weighted_rms_m_s2: float
    warm_start_weighted_rms_m_s2: float
    objective: float
    rate_penalty_share: float
    statistics: SolverStatistics
    active_limits: dict[str, int] = field(default_factory=dict)


def discrete_weighting(name: str, period_s: float) -> tuple[np.ndarray, ...]:
    """(A_w, B_w, C_w, D_w) of the first-order-hold discretisation of weighting ``name``."""
    a, b, c, d, _ = signal.cont2discrete(WEIGHTINGS[name].state_space(), period_s, method="foh")
    return a, b[:, 0], c[0, :], float(d[0, 0])


def filter_states(weighting: tuple[np.ndarray, ...], acceleration: np.ndarray) -> np.ndarray:
    """Filter states z_0..z_N (z_0 = 0) driven by ``acceleration`` a_0..a_N, (n_w, N + 1)."""
    a, b, _, _ = weighting
    states = np.zeros((a.shape[0], acceleration.size))
    for k in range(acceleration.size - 1):
        states[:, k + 1] = a @ states[:, k] + b * acceleration[k]
    return states


def stage_times(t_s: float, period_s: float, substeps: int) -> list[float]:
    """The times at which ``rk4_hold`` evaluates the derivative over one period from ``t_s``,
    in call order (recorded from ``rk4_hold`` itself, so they are the stepper's floats)."""
    times: list[float] = []

    def record(t: float, state: Any, voltage: Any) -> Any:
        times.append(t)
        return state

    rk4_hold(record, t_s, (0.0,), 0.0, period_s, substeps)
    return times


_INTERVAL_CACHE: dict[tuple[str, float, int, bool], Any] = {}
_JIT_OPTIONS = {"jit": True, "compiler": "shell",
                "jit_options": {"flags": ["-O0"], "verbose": False}}


def interval_map(plant: OptimisablePlant, period_s: float, substeps: int,
                 compiled: bool) -> Any:
    """CasADi Function F(x, u, w) -> x+ of one control period: ``rk4_hold`` on the plant's
    right-hand side, w the exogenous inputs at the ``4 substeps`` stage times, stacked."""
    import casadi

    key = (plant.cache_key(), period_s, substeps, compiled)
    if key in _INTERVAL_CACHE:
        return _INTERVAL_CACHE[key]
    ops = casadi_ops()
    n, m = len(plant.state_names), len(plant.input_names)
    stages = 4 * substeps
    x = casadi.SX.sym("x", n)
    u = casadi.SX.sym("u")
    w = casadi.SX.sym("w", m * stages)
    calls = [0]

    def derivative(t_s: float, state: Sequence[Any], voltage: Any) -> tuple[Any, ...]:
        index = calls[0]
        calls[0] += 1
        inputs = [w[m * index + j] for j in range(m)]
        return plant.rhs(ops, state, voltage, inputs)

    advanced = rk4_hold(derivative, 0.0, tuple(x[i] for i in range(n)), u, period_s, substeps)
    if calls[0] != stages:
        raise RuntimeError(f"rk4_hold evaluated the derivative {calls[0]} times, not {stages}")
    options = dict(_JIT_OPTIONS, der_options=_JIT_OPTIONS) if compiled else {}
    function = casadi.Function("pneusus_interval", [x, u, w], [casadi.vertcat(*advanced)],
                               options)
    _INTERVAL_CACHE[key] = function
    return function


def solve_bound(
    plant: OptimisablePlant,
    initial_state: Sequence[float],
    period_s: float,
    step_count: int,
    substeps: int,
    voltage_bound_v: float,
    warm_start: WarmStart,
    settings: BoundSettings,
    report: Report | None = None,
) -> BoundSolution:
    """Solve the problem of the module docstring over ``step_count`` = N periods of
    ``period_s`` (s) from ``initial_state`` with |u| <= ``voltage_bound_v`` (V).

    Raises :class:`BoundError` when IPOPT does not converge or hits the time limit.
    """
    if step_count < 2:
        raise BoundError("the run needs at least two control periods")
    compile_modes = {"auto": (True, False), "yes": (True,), "no": (False,)}[settings.compile]
    for compiled in compile_modes:
        try:
            return _solve(plant, initial_state, period_s, step_count, substeps, voltage_bound_v,
                          warm_start, settings, report, compiled)
        except _CompileError as error:
            if settings.compile == "yes":
                raise BoundError(f"compiling the interval map failed: {error}") from None
            if report is not None:
                report("compiling the interval map failed; using CasADi's virtual machine")
    raise AssertionError("unreachable")


class _CompileError(Exception):
    """Building the compiled interval map or its derivatives failed (no working C compiler)."""


def _solve(
    plant: OptimisablePlant,
    initial_state: Sequence[float],
    period_s: float,
    step_count: int,
    substeps: int,
    voltage_bound_v: float,
    warm_start: WarmStart,
    settings: BoundSettings,
    report: Report | None,
    compiled: bool,
) -> BoundSolution:
    import casadi

    started = time.perf_counter()
    n, m = len(plant.state_names), len(plant.input_names)
    steps = step_count
    time_s = np.arange(steps + 1) * period_s
    weighting = discrete_weighting(settings.weighting, period_s)
    a_w, b_w, c_w, d_w = weighting
    n_w = a_w.shape[0]

    # Exogenous inputs: at the stage times of every interval and at every node.
    stage_inputs = np.array([
        [value for t in stage_times(k * period_s, period_s, substeps)
         for value in plant.exogenous_inputs(t)]
        for k in range(steps)
    ]).T
    node_inputs = np.array([plant.exogenous_inputs(k * period_s) for k in range(steps + 1)]).T

    # Warm start and scaling.
    warm_u = np.asarray(warm_start.voltage_v, dtype=float)[:steps]
    warm_x = np.asarray(warm_start.states, dtype=float)
    if warm_u.shape != (steps,) or warm_x.shape != (n, steps + 1):
        raise BoundError(f"the warm start from {warm_start.source} does not cover the "
                          f"{steps} periods of the run")
    warm_u = np.clip(warm_u, -voltage_bound_v, voltage_bound_v)
    warm_a = np.array([plant.body_acceleration_m_s2(SCALAR_OPS, warm_x[:, k], node_inputs[:, k])
                       for k in range(steps + 1)])
    warm_z = filter_states(weighting, warm_a)
    warm_y = c_w @ warm_z + d_w * warm_a
    x_scale = np.maximum(np.max(np.abs(warm_x), axis=1), plant.scale_floors())
    z_peak = np.max(np.abs(warm_z), axis=1)
    z_scale = np.maximum(z_peak, 1e-9 * max(float(np.max(z_peak)), 1e-300)) if np.any(
        z_peak > 0.0) else np.ones(n_w)
    u_scale = voltage_bound_v
    cost_scale = max(float(np.mean(warm_y**2)), 1e-12)

    # Symbols (scaled variables) and the maps over the grid.
    xs = casadi.MX.sym("x", n, steps + 1)
    zs = casadi.MX.sym("z", n_w, steps + 1)
    us = casadi.MX.sym("u", 1, steps)
    p_stage = casadi.MX.sym("w", m * 4 * substeps, steps)
    p_node = casadi.MX.sym("w_node", m, steps + 1)
    x = xs * casadi.DM(x_scale)
    z = zs * casadi.DM(z_scale)
    u = us * u_scale

    ops = casadi_ops()
    x_node = casadi.SX.sym("x", n)
    w_node = casadi.SX.sym("w", m)
    x_list = [x_node[i] for i in range(n)]
    w_list = [w_node[i] for i in range(m)]
    acceleration_function = casadi.Function(
        "acceleration", [x_node, w_node], [plant.body_acceleration_m_s2(ops, x_list, w_list)])
    limits = plant.physical_limits()
    path = list(plant.path_values(ops, x_list))
    path_names = [limit.name for limit in limits]
    lower = [limit.lower for limit in limits]
    upper = [limit.upper for limit in limits]
    if settings.constrain_rtf:
        path.append(plant.unsaturated_relative_tire_force(ops, x_list, w_list))
        path_names.append("relative_tire_force")
        lower.append(-1.0)
        upper.append(1.0)
    path_function = casadi.Function("path", [x_node, w_node], [casadi.vertcat(*path)])
    rsd_function = casadi.Function(
        "rsd", [x_node], [plant.relative_suspension_deflection(ops, x_list)])

    try:
        step_function = interval_map(plant, period_s, substeps, compiled)
    except RuntimeError as error:
        raise _CompileError(str(error).splitlines()[-1] if str(error) else "") from None
    advanced = step_function.map(steps, "serial")(x[:, :-1], u, p_stage)
    acceleration = acceleration_function.map(steps + 1, "serial")(x, p_node)
    defects_x = (advanced - x[:, 1:]) / casadi.DM(x_scale)
    defects_z = (casadi.DM(a_w) @ z[:, :-1] + casadi.DM(b_w) @ acceleration[:, :-1]
                 - z[:, 1:]) / casadi.DM(z_scale)
    weighted = casadi.DM(c_w).T @ z + d_w * acceleration
    rate = (u[:, 1:] - u[:, :-1]) / period_s
    comfort = casadi.sumsqr(weighted) / (steps + 1)
    penalty = settings.rate_weight_s2 * casadi.sumsqr(rate) / (steps - 1)
    objective = (comfort + penalty) / cost_scale

    constraints = [casadi.vec(defects_x), casadi.vec(defects_z)]
    lbg = [np.zeros(n * steps + n_w * steps)]
    ubg = [np.zeros(n * steps + n_w * steps)]
    inequality_count = 0
    if path_names:
        values = path_function.map(steps, "serial")(x[:, 1:], p_node[:, 1:])
        constraints.append(casadi.vec(values))
        lbg.append(np.tile(lower, steps))
        ubg.append(np.tile(upper, steps))
        inequality_count += len(path_names) * steps
    rsd_nodes = np.flatnonzero(time_s >= settings.rsd_skip_s - 1e-9)
    rsd_nodes = rsd_nodes[rsd_nodes >= 1]
    if settings.constrain_rsd and rsd_nodes.size:
        rsd = rsd_function.map(steps + 1, "serial")(x)
        constraints.append(casadi.vec(rsd[:, rsd_nodes.tolist()]))
        lbg.append(-np.ones(rsd_nodes.size))
        ubg.append(np.ones(rsd_nodes.size))
        inequality_count += rsd_nodes.size

    variables = casadi.vertcat(casadi.vec(xs), casadi.vec(zs), casadi.vec(us))
    parameters = casadi.vertcat(casadi.vec(p_stage), casadi.vec(p_node))
    fixed_x = np.full((n, steps + 1), np.nan)
    fixed_x[:, 0] = np.asarray(initial_state, dtype=float) / x_scale
    lbx = np.concatenate([
        np.where(np.isnan(fixed_x), -np.inf, fixed_x).ravel(order="F"),
        np.concatenate([np.zeros(n_w), np.full(n_w * steps, -np.inf)]),
        -np.ones(steps),
    ])
    ubx = np.concatenate([
        np.where(np.isnan(fixed_x), np.inf, fixed_x).ravel(order="F"),
        np.concatenate([np.zeros(n_w), np.full(n_w * steps, np.inf)]),
        np.ones(steps),
    ])
    warm_scaled_x = warm_x / x_scale[:, None]
    warm_scaled_x[:, 0] = fixed_x[:, 0]
    guess = np.concatenate([warm_scaled_x.ravel(order="F"),
                            (warm_z / z_scale[:, None]).ravel(order="F"), warm_u / u_scale])
    parameter_values = np.concatenate([stage_inputs.ravel(order="F"),
                                       node_inputs.ravel(order="F")])

    progress = _Progress(variables.numel(), sum(c.numel() for c in constraints),
                         parameters.numel(), report)
    options = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": int(settings.max_iterations),
        "ipopt.max_wall_time": float(settings.time_limit_s),
        "ipopt.tol": float(settings.tolerance),
        "iteration_callback": progress,
    }
    nlp = {"x": variables, "p": parameters, "f": objective, "g": casadi.vertcat(*constraints)}
    try:
        solver = casadi.nlpsol("comfort_bound", "ipopt", nlp, options)
    except RuntimeError as error:
        if not compiled:
            raise
        raise _CompileError(str(error).splitlines()[-1] if str(error) else "") from None
    build_s = time.perf_counter() - started
    if report is not None:
        report(f"problem built in {build_s:.1f} s: {variables.numel()} variables, "
               f"{n * steps + n_w * steps} equality and {inequality_count} inequality "
               f"constraints, interval map {'compiled' if compiled else 'interpreted'}; "
               "solving")
    solve_started = progress.started = time.perf_counter()
    result = solver(x0=guess, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg),
                    ubg=np.concatenate(ubg), p=parameter_values)
    solve_s = time.perf_counter() - solve_started
    stats = solver.stats()
    statistics = SolverStatistics(
        status=str(stats.get("return_status", "unknown")),
        success=bool(stats.get("success", False)),
        iterations=int(stats.get("iter_count", progress.iterations)),
        solve_wall_time_s=solve_s,
        build_wall_time_s=build_s,
        compiled=compiled,
        variables=int(variables.numel()),
        equality_constraints=n * steps + n_w * steps,
        inequality_constraints=inequality_count,
    )
    if statistics.status in TIME_LIMIT_STATUSES:
        raise BoundError(
            f"IPOPT hit the time limit of {settings.time_limit_s:g} s after "
            f"{statistics.iterations} iterations ({statistics.status}); no bound")
    if not statistics.success:
        hint = (" (the constraints cannot be met from this initial state)"
                if "Infeasible" in statistics.status else "")
        raise BoundError(f"IPOPT did not converge: {statistics.status} after "
                          f"{statistics.iterations} iterations{hint}; no bound")

    solution = np.array(result["x"], dtype=float).ravel()
    split_x = n * (steps + 1)
    split_z = split_x + n_w * (steps + 1)
    states = solution[:split_x].reshape((n, steps + 1), order="F") * x_scale[:, None]
    filters = solution[split_x:split_z].reshape((n_w, steps + 1), order="F") * z_scale[:, None]
    voltage = solution[split_z:] * u_scale
    node_acceleration = np.array([
        plant.body_acceleration_m_s2(SCALAR_OPS, states[:, k], node_inputs[:, k])
        for k in range(steps + 1)])
    y = c_w @ filters + d_w * node_acceleration
    comfort_value = float(np.mean(y**2))
    penalty_value = settings.rate_weight_s2 * float(np.mean((np.diff(voltage) / period_s) ** 2))
    active = {}
    if path_names:
        path_values = np.array(path_function.map(steps, "serial")(states[:, 1:],
                                                                   node_inputs[:, 1:]))
        for row, name in enumerate(path_names):
            margin = np.minimum(path_values[row] - lower[row], upper[row] - path_values[row])
            active[name] = int(np.count_nonzero(margin <= 1e-6 * max(1.0, abs(upper[row]))))
    active["valve_voltage_v"] = int(np.count_nonzero(
        np.abs(voltage) >= voltage_bound_v * (1.0 - 1e-6)))
    return BoundSolution(
        time_s=time_s,
        voltage_v=np.append(voltage, voltage[-1]),
        states=states,
        body_acceleration_m_s2=node_acceleration,
        weighted_acceleration_m_s2=y,
        weighted_rms_m_s2=math.sqrt(comfort_value),
        warm_start_weighted_rms_m_s2=float(np.sqrt(np.mean(warm_y**2))),
        objective=comfort_value + penalty_value,
        rate_penalty_share=penalty_value / max(comfort_value + penalty_value, 1e-300),
        statistics=statistics,
        active_limits=active,
    )


def _progress_class() -> type:
    import casadi

    class Progress(casadi.Callback):
        """IPOPT iteration callback: one stderr line every few iterations."""

        def __init__(self, nx: int, ng: int, np_: int, report: Report | None) -> None:
            casadi.Callback.__init__(self)
            self.nx, self.ng, self.np_ = nx, ng, np_
            self.report = report
            self.iterations = 0
            self.started = time.perf_counter()
            self.construct("comfort_bound_progress", {})

        def get_n_in(self) -> int:
            return casadi.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, index: int) -> str:
            return casadi.nlpsol_out(index)

        def get_name_out(self, index: int) -> str:
            return "ret"

        def get_sparsity_in(self, index: int) -> Any:
            name = casadi.nlpsol_out(index)
            sizes = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng,
                     "p": self.np_, "lam_p": self.np_}
            return casadi.Sparsity.dense(sizes.get(name, 0), 1 if name in sizes else 0)

        def eval(self, arguments: Sequence[Any]) -> list[Any]:
            self.iterations += 1
            if self.report is not None and (self.iterations <= 3 or self.iterations % 5 == 0):
                objective = float(arguments[casadi.nlpsol_out().index("f")])
                self.report(f"  IPOPT iteration {self.iterations}: objective "
                            f"{objective:.5g} of the warm start's, "
                            f"{time.perf_counter() - self.started:.1f} s")
            return [0]

    return Progress


def _Progress(nx: int, ng: int, np_: int, report: Report | None) -> Any:  # noqa: N802
    """A CasADi iteration callback reporting progress (the class needs CasADi, loaded lazily)."""
    return _progress_class()(nx, ng, np_, report)
