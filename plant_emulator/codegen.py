"""Straight-line Python generated from equations written against :mod:`plant_emulator.ops`.

The offline loop's cost is mostly the paper plant's RK4 period: four calls of
:meth:`~plant_emulator.model.QuarterCar.rhs` per substep, each a chain of Python calls and
attribute look-ups around some thirty float operations. This module removes the calls without a
second copy of the model: it runs the *same* code (``rk4_hold`` over ``QuarterCar.rhs`` and the
row's derived quantities) once on :class:`Symbol` objects with :data:`TRACING_OPS`, records
every float operation in evaluation order, and compiles the record into one Python function.

Why the generated function returns bit-for-bit the floats of the code it was traced from:

* every operation is emitted as the same binary IEEE operation on the same operands, in the same
  order (no reassociation, no algebraic simplification);
* constants (parameters, step sizes) are folded exactly as Python folds them at run time, since
  an operation on two plain floats is evaluated by Python during the trace, and they are written
  with ``repr``, which round-trips a float exactly;
* ``fmin``, ``fmax`` and ``if_else`` are emitted as the same conditional expressions as
  :data:`~plant_emulator.ops.SCALAR_OPS`' functions, and ``sqrt``/``exp``/... as the same
  :mod:`math` functions;
* common subexpressions are shared: an identical operation on identical operands gives the
  identical float, so evaluating it once changes nothing. This is what makes the road and load,
  which the derivative evaluates at t + h/2 for both k2 and k3, and the row's forces, which are
  k1's, cost once.

Functions of time (road, load, modelling error) are not traced into: they enter as calls of the
given Python callables (:meth:`Tracer.call`), each evaluated once per distinct argument.
``tests/emulator/test_codegen.py`` checks the equality against the traced code itself.
"""

from __future__ import annotations

import collections
import functools
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

from plant_emulator.ops import MathOps

Operand = Any  # a Symbol or a plain number


class Symbol:
    """A traced value: the name of a local variable of the generated function."""

    __slots__ = ("name", "tracer")

    def __init__(self, tracer: Tracer, name: str) -> None:
        self.tracer = tracer
        self.name = name

    def _binary(self, operator: str, other: Operand, reflected: bool = False) -> Any:
        left, right = (other, self) if reflected else (self, other)
        return self.tracer.emit(f"{{}} {operator} {{}}", left, right)

    def __add__(self, other: Operand) -> Any:
        return self._binary("+", other)

    def __radd__(self, other: Operand) -> Any:
        return self._binary("+", other, True)

    def __sub__(self, other: Operand) -> Any:
        return self._binary("-", other)

    def __rsub__(self, other: Operand) -> Any:
        return self._binary("-", other, True)

    def __mul__(self, other: Operand) -> Any:
        return self._binary("*", other)

    def __rmul__(self, other: Operand) -> Any:
        return self._binary("*", other, True)

    def __truediv__(self, other: Operand) -> Any:
        return self._binary("/", other)

    def __rtruediv__(self, other: Operand) -> Any:
        return self._binary("/", other, True)

    def __pow__(self, other: Operand) -> Any:
        return self._binary("**", other)

    def __rpow__(self, other: Operand) -> Any:
        return self._binary("**", other, True)

    def __neg__(self) -> Any:
        return self.tracer.emit("-{}", self)

    def __lt__(self, other: Operand) -> Any:
        return self._binary("<", other)

    def __le__(self, other: Operand) -> Any:
        return self._binary("<=", other)

    def __gt__(self, other: Operand) -> Any:
        return self._binary(">", other)

    def __ge__(self, other: Operand) -> Any:
        return self._binary(">=", other)

    def __bool__(self) -> bool:
        raise TypeError("a traced value has no truth value: use ops.if_else, not Python's if")


class Tracer:
    """Records operations on :class:`Symbol` objects as lines of Python."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []
        """(local name, expression) of every recorded operation, in evaluation order."""
        self.names: dict[str, object] = {}
        self.parameters: list[str] = []
        """Names of the factory's numeric arguments (:meth:`parameter`), in order."""
        self._arguments: list[str] = []
        self._seen: dict[str, Symbol] = {}
        self._functions: dict[int, str] = {}
        """Name of each called function by id (the function is kept alive in :attr:`names`)."""

    def argument(self, name: str) -> Symbol:
        """A parameter of the generated function."""
        self._arguments.append(name)
        return Symbol(self, name)

    def parameter(self, name: str) -> Symbol:
        """A number the generated function's factory binds (a plant parameter traced as a
        symbol instead of being folded in: the source then fits every value of it)."""
        self.parameters.append(name)
        return Symbol(self, name)

    def _text(self, operand: Operand) -> str:
        if isinstance(operand, Symbol):
            return operand.name
        if isinstance(operand, bool) or not isinstance(operand, int | float):
            raise TypeError(f"cannot trace an operand of type {type(operand).__name__}")
        if isinstance(operand, float) and not math.isfinite(operand):
            return self.constant(operand)
        return f"({operand!r})"

    def constant(self, value: object) -> str:
        """A name bound to ``value`` in the generated function's globals."""
        name = f"_c{len(self.names)}"
        self.names[name] = value
        return name

    def emit(self, template: str, *operands: Operand) -> Symbol:
        """A new local ``= template.format(operands)``, or the existing one of the same text."""
        expression = template.format(*(self._text(operand) for operand in operands))
        existing = self._seen.get(expression)
        if existing is not None:
            return existing
        symbol = Symbol(self, f"v{len(self._seen)}")
        self._seen[expression] = symbol
        self.lines.append((symbol.name, expression))
        return symbol

    def call(self, function: Callable[..., float], *operands: Operand) -> Any:
        """``function(*operands)``: evaluated now for plain numbers, else emitted as a call."""
        if not any(isinstance(operand, Symbol) for operand in operands):
            return function(*operands)
        name = self._functions.get(id(function))
        if name is None:
            name = self._functions[id(function)] = self.constant(function)
        return self.emit(f"{name}({', '.join('{}' for _ in operands)})", *operands)

    def compile(self, name: str, outputs: Sequence[Operand]) -> Callable[..., tuple[Any, ...]]:
        """The function of the recorded arguments that returns ``outputs``.

        The called functions and other constants enter the generated code as closure variables,
        so its source depends only on the traced numbers: a sweep's runs on one plant compile it
        once (:func:`_factory`)."""
        returned = ", ".join(self._text(value) for value in outputs)
        body, returned = _nested(self.lines, returned)
        source = "\n".join([
            f"def _make({', '.join(self.names)}):",
            f"  def {name}({', '.join(self._arguments)}):",
            *(f"    {local} = {expression}" for local, expression in body),
            f"    return ({returned},)",
            f"  return {name}",
        ])
        function = _factory(source)(*self.names.values())
        function.source = source  # type: ignore[attr-defined]
        return function  # type: ignore[no-any-return]

    def typed_source(self, name: str, outputs: Sequence[Operand]) -> str:
        """Module-level source of ``make_<name>(parameters..., functions...)`` returning the
        function of the recorded arguments, annotated for mypyc (every number a float, every
        called function of one float); it uses ``_math``, which its module imports (``import
        math as _math``, the name :meth:`compile` binds)."""
        returned = ", ".join(self._text(value) for value in outputs)
        body, returned = _nested(self.lines, returned)
        factory_arguments = [*(f"{parameter}: float" for parameter in self.parameters),
                             *(f"{constant}: Callable[[float], float]"
                               for constant in self.names)]
        return "\n".join([
            f"def make_{name}({', '.join(factory_arguments)}) -> Callable[..., tuple[float, ...]]:",
            f"    def {name}({', '.join(f'{argument}: float' for argument in self._arguments)}"
            f") -> tuple[float, ...]:",
            *(f"        {local} = {expression}" for local, expression in body),
            f"        return ({returned},)",
            f"    return {name}",
        ])


_LOCAL = re.compile(r"\bv\d+\b")


def _nested(lines: list[tuple[str, str]], returned: str) -> tuple[list[tuple[str, str]], str]:
    """The lines with every local that is used once written into its user, in parentheses.

    Python then evaluates the same operations on the same operands (only the stores and loads
    of the temporaries go), so the floats are the same; the operations have no side effects, so
    their order within a line does not matter."""
    uses = collections.Counter(_LOCAL.findall(returned))
    for _, expression in lines:
        uses.update(_LOCAL.findall(expression))
    inline: dict[str, str] = {}

    def substitute(expression: str) -> str:
        return _LOCAL.sub(lambda match: inline.get(match.group(), match.group()), expression)

    body = []
    for local, expression in lines:
        expression = substitute(expression)
        if uses[local] == 1:
            inline[local] = f"({expression})"
        else:
            body.append((local, expression))
    return body, substitute(returned)


@functools.lru_cache(maxsize=64)
def _factory(source: str) -> Callable[..., Callable[..., tuple[Any, ...]]]:
    namespace: dict[str, object] = {"_math": math}
    exec(compile(source, "<generated by plant_emulator.codegen>", "exec"), namespace)
    return namespace["_make"]  # type: ignore[return-value]


def _math_function(function_name: str) -> Callable[[Operand], Any]:
    math_function = getattr(math, function_name)

    def traced(value: Operand) -> Any:
        if isinstance(value, Symbol):
            return value.tracer.emit(f"_math.{function_name}({{}})", value)
        return math_function(value)

    return traced


def _conditional(template: str, scalar: Callable[..., Any]) -> Callable[..., Any]:
    def traced(*operands: Operand) -> Any:
        for operand in operands:
            if isinstance(operand, Symbol):
                return operand.tracer.emit(template, *operands)
        return scalar(*operands)

    return traced


TRACING_OPS = MathOps(
    name="tracing",
    sqrt=_math_function("sqrt"),
    exp=_math_function("exp"),
    log=_math_function("log"),
    sin=_math_function("sin"),
    cos=_math_function("cos"),
    fabs=_math_function("fabs"),
    # The same expressions as SCALAR_OPS' _fmin, _fmax and _if_else.
    fmin=_conditional("{0} if {0} < {1} else {1}", lambda a, b: a if a < b else b),
    fmax=_conditional("{0} if {0} > {1} else {1}", lambda a, b: a if a > b else b),
    if_else=_conditional("{1} if {0} else {2}", lambda c, a, b: a if c else b),
)
"""The namespace that records: equations run on it produce :class:`Symbol` objects."""


def trace_period(
    tracer: Tracer,
    plant: Any,
    period_s: Operand,
    substeps: int,
    rhs: Callable[..., tuple[Any, ...]],
    row: Callable[..., tuple[Any, ...]],
) -> tuple[Any, ...]:
    """Record ``rk4_hold`` of ``rhs`` over ``period_s`` in ``substeps`` substeps and ``row`` at
    ``t_s`` on ``tracer``: the outputs (the state after the period, then the row's values), of
    the arguments ``t_s, x0, .., xn, u``.

    ``rhs(t, x, u, road_height, road_velocity, mass)`` is the plant's derivative on traced
    values with its functions of time given; ``row(state, road_height, road_velocity, mass)``
    the recorded row's values at ``t_s`` (the stepper's layout). ``plant.road.height_m``,
    ``.velocity_m_s`` and ``plant.mass.mass_kg`` enter as calls, each evaluated once per
    distinct time. ``period_s`` is a number or a :meth:`Tracer.parameter`."""
    from plant_emulator.integrator import rk4_hold  # the integrator imports the paper model

    # One bound method each: the tracer shares a call only of the same function object.
    height, velocity, load = plant.road.height_m, plant.road.velocity_m_s, plant.mass.mass_kg
    t_s = tracer.argument("t_s")
    state = tuple(tracer.argument(f"x{i}") for i in range(len(plant.state_names)))
    voltage = tracer.argument("u")

    def derivative(t: Any, x: Sequence[Any], u: Any) -> tuple[Any, ...]:
        # What the plant's derivative() does, with its functions of time as calls.
        return rhs(t, x, u, tracer.call(height, t), tracer.call(velocity, t),
                   tracer.call(load, t))

    mass_kg = tracer.call(load, t_s)
    road_m = tracer.call(height, t_s)
    values = row(state, road_m, tracer.call(velocity, t_s), mass_kg)
    advanced = rk4_hold(derivative, t_s, state, voltage, period_s, substeps)
    return (*advanced, *values)


def compile_period(
    plant: Any,
    name: str,
    period_s: float,
    substeps: int,
    rhs: Callable[..., tuple[Any, ...]],
    row: Callable[..., tuple[Any, ...]],
) -> Callable[..., tuple[Any, ...]]:
    """A plant's period traced into one function ``f(t_s, x0, .., xn, u)`` -> (the state after
    ``rk4_hold`` over ``period_s`` in ``substeps`` substeps, then ``row``'s values at ``t_s``):
    :func:`trace_period` with the plant's numbers folded in, compiled by Python."""
    tracer = Tracer()
    return tracer.compile(name, trace_period(tracer, plant, period_s, substeps, rhs, row))
