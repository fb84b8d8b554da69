"""Injectable math namespaces for equations that are evaluated both numerically and symbolically.

The physical plant's right-hand side (:mod:`plant_emulator.physical`) and the ISO 6358 valve
flow (:mod:`plant_emulator.pneumatics`) are written once against a namespace ``ops`` with the
functions below, so the same expressions run

* on plain Python floats with :data:`SCALAR_OPS` (built on :mod:`math` and the builtins; no
  numpy, because the integrator calls the right-hand side about eight times per RK4 substep from
  pure Python), and
* on CasADi ``SX``/``MX`` symbols with :func:`casadi_ops` (for optimal-control bounds and exact
  Jacobians).

Rules for code written against ``ops``: use only ``+ - * / **``, comparisons and these functions;
never a Python ``if`` on a state-dependent value (use ``ops.if_else``); and make both branches
of every ``if_else`` finite for every input (the scalar version evaluates both eagerly, and a
NaN in an untaken CasADi branch poisons derivatives), e.g. ``sqrt(fmax(x, 0))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


def _if_else(condition: Any, if_true: Any, if_false: Any) -> Any:
    """``if_true`` when ``condition`` holds, else ``if_false`` (both already evaluated)."""
    return if_true if condition else if_false


def _fmin(a: float, b: float) -> float:
    return a if a < b else b


def _fmax(a: float, b: float) -> float:
    return a if a > b else b


@dataclass(frozen=True)
class MathOps:
    """A math namespace: the functions equations may use besides arithmetic and comparisons.

    Attributes:
        name: "scalar" or "casadi".
        sqrt, exp, log, sin, cos, fabs: the usual elementary functions.
        fmin, fmax: minimum and maximum of two values.
        if_else: ``if_else(condition, a, b)``: a where the condition holds, else b.
    """

    name: str
    sqrt: Any
    exp: Any
    log: Any
    sin: Any
    cos: Any
    fabs: Any
    fmin: Any
    fmax: Any
    if_else: Any


SCALAR_OPS = MathOps(
    name="scalar",
    sqrt=math.sqrt,
    exp=math.exp,
    log=math.log,
    sin=math.sin,
    cos=math.cos,
    fabs=math.fabs,
    fmin=_fmin,
    fmax=_fmax,
    if_else=_if_else,
)
"""Float backend on :mod:`math` (the default; fast, no numpy)."""


def casadi_ops() -> MathOps:
    """The CasADi backend (imported lazily: the scalar path never loads CasADi)."""
    import casadi

    def if_else(condition: Any, if_true: Any, if_false: Any) -> Any:
        return casadi.if_else(condition, if_true, if_false)

    return MathOps(
        name="casadi",
        sqrt=casadi.sqrt,
        exp=casadi.exp,
        log=casadi.log,
        sin=casadi.sin,
        cos=casadi.cos,
        fabs=casadi.fabs,
        fmin=casadi.fmin,
        fmax=casadi.fmax,
        if_else=if_else,
    )
