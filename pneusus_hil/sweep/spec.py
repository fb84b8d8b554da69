"""Sweep specifications: a base scenario, controllers, rates, grid axes and Monte Carlo axes.

A sweep TOML (see ``scenarios/sweep-example.toml``)::

    name = "valve-and-speed"
    controllers = ["skyhook", "lqr"]      # passive always runs too: every run's reference
    rates_hz = [200.0]

    [scenario]                            # or: scenario = "bump" / "my-scenario.toml"
    base = "bump"                         # the fields of a scenario file
    duration_s = 1.0
    road = { kind = "bump", amplitude_m = 0.04, length_m = 3.0, speed_m_s = 10.0 }

    [grid]                                # every combination (a full factorial)
    "road.speed_m_s" = [5.0, 10.0, 20.0]                     # a list of values
    "road.amplitude_m" = { start = 0.02, stop = 0.06, count = 3 }   # or step = 0.02
    mass = [{ kind = "constant", value_kg = 500.0 }, { kind = "step", final_kg = 700.0 }]

    sensor_path = false                   # true: every controller but passive runs through
                                          # the daemon's measurement path (default false)

    [monte_carlo]                         # N samples at every grid point, seeded
    samples = 10
    seed = 1
    [monte_carlo.axes]
    "plant.valve_flow_gain_kg_s_v" = { distribution = "uniform", relative = 0.2 }
    "plant.pneumatic_stiffness_n_m" = { distribution = "normal", std = 300.0 }

An **axis** is a dotted path into the scenario-file schema (``duration_s``, ``base``,
``plant.*``, ``road.*``, ``mass.*``, ``initial_state.*``, ``controller.*``,
``controller.performance.*``, ``controller.skyhook.*``, ...) or a whole table (``road``,
``mass``); quoted keys and nested tables mean the same. A value is set into a copy of the base
table and the result is validated by the scenario code itself
(:func:`pneusus_hil.sim.scenario.scenario_from_mapping`), so every field is reachable and
checked the same way as in a scenario file. Ranges are inclusive: ``count`` values from
``start`` to ``stop``, or ``start, start + step, ... <= stop`` (integers stay integers).

Distributions (``distribution = ...``): ``uniform`` (``low``, ``high``, or ``relative``
(+-fraction) or ``half_width`` around ``center``), ``normal`` (``mean``, and ``std`` or
``relative`` = std / |mean|), ``loguniform`` (``low``, ``high`` > 0), ``integers`` (``low``,
``high``, both included) and ``choice`` (``values``). ``center`` and ``mean`` default to the
base scenario's value at that path. Every axis draws its ``samples`` values at once in the
order the axes are written, from one ``numpy.random.default_rng(seed)``; every grid point gets
the same samples (common random numbers across the grid).

The plan (:func:`plan_sweep`) is every grid point x sample x rate x controller; each resolved
scenario is built and validated before anything runs, and a bad one is one
:class:`~pneusus_hil.errors.ConfigError` naming the file, the run, the field, the value and
what is allowed.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pneusus_hil.config import (
    boolean,
    integer,
    load_toml,
    number,
    reject_unknown_keys,
    table,
    text,
)
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import MAXIMUM_RATE_HZ, MINIMUM_RATE_HZ
from pneusus_hil.sim.scenario import BUILTIN_SCENARIOS, Scenario, scenario_from_mapping
from pneusus_hil.sweep.engine import estimate_run_s
from pneusus_hil.sweep.identity import flatten_scenario, run_key, scenario_key
from pneusus_hil.sweep.run import SENSOR_PATH_COST, RunSpec, keyed_scenario

REFERENCE_CONTROLLER = "passive"
DEFAULT_RATES_HZ: tuple[float, ...] = (500.0,)
MAXIMUM_RUNS = 1_000_000
MAXIMUM_SAMPLES = 1_000_000
MAXIMUM_RANGE_COUNT = 100_000

_TOP_LEVEL = ("name", "controllers", "rates_hz", "scenario", "grid", "monte_carlo",
              "sensor_path")
_MONTE_CARLO = ("samples", "seed", "axes")
_RANGE_KEYS = ("start", "stop", "count", "step")
_KIND_TABLES = ("road", "mass")
_DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high", "center", "relative", "half_width"),
    "normal": ("mean", "std", "relative"),
    "loguniform": ("low", "high"),
    "integers": ("low", "high"),
    "choice": ("values",),
}


@dataclass(frozen=True)
class GridAxis:
    """A grid axis: a dotted path and its values (in order)."""

    path: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo axis: a dotted path and how its values are drawn.

    Attributes:
        path: the dotted path into the scenario schema.
        kind: ``uniform``, ``normal``, ``loguniform``, ``integers`` or ``choice``.
        parameters: the resolved parameters (``low``/``high``, ``mean``/``std``, ``values``).
    """

    path: str
    kind: str
    parameters: Mapping[str, Any]

    def draw(self, generator: np.random.Generator, count: int) -> list[Any]:
        """``count`` values as plain Python numbers (or the chosen values)."""
        p = self.parameters
        if self.kind == "uniform":
            return [float(v) for v in generator.uniform(p["low"], p["high"], count)]
        if self.kind == "normal":
            return [float(v) for v in generator.normal(p["mean"], p["std"], count)]
        if self.kind == "loguniform":
            low, high = math.log(p["low"]), math.log(p["high"])
            return [float(math.exp(v)) for v in generator.uniform(low, high, count)]
        if self.kind == "integers":
            return [int(v) for v in generator.integers(p["low"], p["high"], count,
                                                       endpoint=True)]
        indices = generator.integers(0, len(p["values"]), count)
        return [copy.deepcopy(p["values"][int(i)]) for i in indices]


@dataclass(frozen=True)
class MonteCarlo:
    """``samples`` draws of every axis from ``numpy.random.default_rng(seed)``."""

    samples: int
    seed: int
    axes: tuple[Distribution, ...]

    def draws(self) -> list[dict[str, Any]]:
        """One ``{path: value}`` per sample (axes in order, each drawn all at once)."""
        generator = np.random.default_rng(self.seed)
        columns = {axis.path: axis.draw(generator, self.samples) for axis in self.axes}
        return [{path: values[i] for path, values in columns.items()}
                for i in range(self.samples)]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep file.

    Attributes:
        name: the sweep's name (default: the file's stem).
        source: the file (errors name it).
        controllers: controllers to run, passive first.
        rates_hz: control rates in Hz.
        base: the base scenario table in the scenario-file schema.
        grid: the grid axes (empty: one point).
        monte_carlo: the Monte Carlo axes (None: one sample per point).
        sensor_path: every controller but passive (the reference) runs through the daemon's
            measurement and command paths (``RunSpec.sensor_path``; its key says so).
    """

    name: str
    source: str | None
    controllers: tuple[str, ...]
    rates_hz: tuple[float, ...]
    base: Mapping[str, Any]
    grid: tuple[GridAxis, ...] = ()
    monte_carlo: MonteCarlo | None = None
    sensor_path: bool = False

    @property
    def axis_paths(self) -> tuple[str, ...]:
        """Every axis path, grid first."""
        mc = self.monte_carlo.axes if self.monte_carlo else ()
        return tuple(dict.fromkeys([a.path for a in self.grid] + [a.path for a in mc]))


@dataclass(frozen=True)
class PlannedRun:
    """One row of the sweep's table before it runs.

    Attributes:
        label: ``p<point>-s<sample>`` (the parts that exist), unique per scenario.
        point, sample: grid point and Monte Carlo sample indices (0 when there is none).
        axes: ``{path: value}`` of every axis at this run.
        resolved: :func:`pneusus_hil.sweep.identity.flatten_scenario` of the built scenario.
        scenario_key: shared by every controller on this scenario and rate.
        spec: what the executor runs (controller, rate, content key).
    """

    label: str
    point: int
    sample: int
    axes: Mapping[str, Any]
    resolved: Mapping[str, Any]
    scenario_key: str
    spec: RunSpec

    @property
    def run_label(self) -> str:
        """``<label>/<controller>@<rate>Hz``."""
        return f"{self.label}/{self.spec.controller}@{self.spec.rate_hz:g}Hz"


# --- reading --------------------------------------------------------------------------------


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep TOML (see the module docstring); every error is a
    :class:`ConfigError` naming the file."""
    source = str(path)
    values = load_toml(path)
    return sweep_from_mapping(values, source, Path(path).stem, Path(path).resolve().parent)


def sweep_from_mapping(
    values: Mapping[str, Any], source: str | None, default_name: str, directory: Path
) -> SweepSpec:
    """A :class:`SweepSpec` from parsed TOML ``values``; ``directory`` resolves a relative
    ``scenario = "file.toml"``."""
    reject_unknown_keys(values, _TOP_LEVEL, "", source)
    name = text(values.get("name", default_name), "name", source)
    base = _base_table(values.get("scenario", {"base": "paper"}), source, directory)
    try:
        base_scenario = scenario_from_mapping(base, source, name)
    except ConfigError as error:
        raise ConfigError(f"scenario.{error.field}", error.value, error.allowed,
                          source) from None
    controllers = _controllers(values, source)
    rates = _rates(values, source)
    grid = tuple(_grid_axes(table(values.get("grid", {}), "grid", source), "", source))
    monte_carlo = None
    if "monte_carlo" in values:
        monte_carlo = _monte_carlo(values["monte_carlo"], base_scenario, source)
    sensor_path = boolean(values.get("sensor_path", False), "sensor_path", source)
    spec = SweepSpec(name, source, controllers, rates, base, grid, monte_carlo, sensor_path)
    seen: set[str] = set()
    for path in [a.path for a in grid] + [a.path for a in (monte_carlo.axes if monte_carlo
                                                            else ())]:
        if path in seen:
            raise ConfigError(path, path, "an axis may appear once (grid or monte_carlo)",
                              source)
        seen.add(path)
    _check_axes(spec)
    count = run_count(spec)
    if count > MAXIMUM_RUNS:
        raise ConfigError("grid", count, f"too many runs; allowed: at most {MAXIMUM_RUNS}",
                          source)
    return spec


def _base_table(value: Any, source: str | None, directory: Path) -> dict[str, Any]:
    if isinstance(value, str):
        if value in BUILTIN_SCENARIOS:
            return {"base": value}
        path = Path(value)
        path = path if path.is_absolute() else directory / path
        if path.suffix != ".toml" or not path.exists():
            raise ConfigError("scenario", value,
                              f"a built-in scenario ({', '.join(BUILTIN_SCENARIOS)}), a path to "
                              "a scenario .toml (relative to this file) or a [scenario] table",
                              source)
        return dict(load_toml(path))
    return copy.deepcopy(dict(table(value, "scenario", source)))


def _controllers(values: Mapping[str, Any], source: str | None) -> tuple[str, ...]:
    from pneusus_hil.control.registry import CONTROLLER_NAMES

    raw = values.get("controllers")
    if not isinstance(raw, list) or not raw:
        raise ConfigError("controllers", raw, "must be a non-empty array of controller names",
                          source)
    for name in raw:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}",
                              source)
    return tuple(dict.fromkeys([REFERENCE_CONTROLLER, *raw]))


def _rates(values: Mapping[str, Any], source: str | None) -> tuple[float, ...]:
    raw = values.get("rates_hz", list(DEFAULT_RATES_HZ))
    if not isinstance(raw, list) or not raw:
        raise ConfigError("rates_hz", raw, "must be a non-empty array of rates in Hz", source)
    return tuple(dict.fromkeys(
        number(v, "rates_hz", low=MINIMUM_RATE_HZ, high=MAXIMUM_RATE_HZ, source=source)
        for v in raw
    ))


def _is_range(value: Any) -> bool:
    return isinstance(value, Mapping) and "start" in value


def _grid_axes(values: Mapping[str, Any], prefix: str, source: str | None) -> list[GridAxis]:
    axes: list[GridAxis] = []
    for key, value in values.items():
        path = f"{prefix}{key}"
        field = f"grid.{path}"
        if isinstance(value, list):
            if not value:
                raise ConfigError(field, value, "must be a non-empty array", source)
            axes.append(GridAxis(path, tuple(value)))
        elif _is_range(value):
            axes.append(GridAxis(path, tuple(_range(value, field, source))))
        elif isinstance(value, Mapping):
            if not value:
                raise ConfigError(field, value, "an empty table is no axis", source)
            axes.extend(_grid_axes(value, f"{path}.", source))
        else:
            raise ConfigError(field, value, "must be an array of values or a range "
                              "{ start, stop, count } / { start, stop, step }", source)
    return axes


def _range(values: Mapping[str, Any], field: str, source: str | None) -> list[Any]:
    reject_unknown_keys(values, _RANGE_KEYS, f"{field}.", source)
    if ("count" in values) == ("step" in values):
        raise ConfigError(field, dict(values), "a range needs exactly one of count or step",
                          source)
    start = number(values["start"], f"{field}.start", source=source)
    stop = number(values.get("stop"), f"{field}.stop", source=source)
    if "count" in values:
        count = integer(values["count"], f"{field}.count", low=1, high=MAXIMUM_RANGE_COUNT,
                        source=source)
        if count == 1:
            return [values["start"]]
        return [float(v) for v in np.linspace(start, stop, count)]
    step = number(values["step"], f"{field}.step", low=0.0, low_inclusive=False, source=source)
    if stop < start:
        raise ConfigError(f"{field}.stop", values["stop"], f"must be >= start ({start:g})",
                          source)
    count = math.floor((stop - start) / step * (1.0 + 1e-12) + 1e-9) + 1
    if count > MAXIMUM_RANGE_COUNT:
        raise ConfigError(field, dict(values),
                          f"at most {MAXIMUM_RANGE_COUNT} values in a range", source)
    integral = all(isinstance(values[k], int) and not isinstance(values[k], bool)
                   for k in ("start", "stop", "step"))
    if integral:
        return list(range(values["start"], values["stop"] + 1, values["step"]))
    return [float(start + i * step) for i in range(count)]


def _monte_carlo(value: Any, base: Scenario, source: str | None) -> MonteCarlo:
    values = table(value, "monte_carlo", source)
    reject_unknown_keys(values, _MONTE_CARLO, "monte_carlo.", source)
    samples = integer(values.get("samples"), "monte_carlo.samples", low=1,
                      high=MAXIMUM_SAMPLES, source=source)
    seed = integer(values.get("seed"), "monte_carlo.seed", low=0, high=2**63 - 1,
                   source=source)
    axes_table = table(values.get("axes", {}), "monte_carlo.axes", source)
    axes = tuple(_distributions(axes_table, "", flatten_scenario(base), source))
    if not axes:
        raise ConfigError("monte_carlo.axes", dict(axes_table),
                          "name at least one axis with a distribution", source)
    return MonteCarlo(samples, seed, axes)


def _distributions(values: Mapping[str, Any], prefix: str, base: Mapping[str, Any],
                   source: str | None) -> list[Distribution]:
    result: list[Distribution] = []
    for key, value in values.items():
        path = f"{prefix}{key}"
        field = f"monte_carlo.axes.{path}"
        if isinstance(value, Mapping) and "distribution" in value:
            result.append(_distribution(path, value, base, field, source))
        elif isinstance(value, Mapping) and value:
            result.extend(_distributions(value, f"{path}.", base, source))
        else:
            raise ConfigError(field, value, "must be a table with a distribution ("
                              f"{', '.join(_DISTRIBUTIONS)})", source)
    return result


def _centre(path: str, values: Mapping[str, Any], key: str, base: Mapping[str, Any],
            field: str, source: str | None) -> float:
    if key in values:
        return number(values[key], f"{field}.{key}", source=source)
    value = base.get(path)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{field}.{key}", None, "give it: the base scenario has no number "
                          "at this path", source)
    return float(value)


def _distribution(path: str, values: Mapping[str, Any], base: Mapping[str, Any], field: str,
                  source: str | None) -> Distribution:
    values = dict(values)
    kind = values.pop("distribution")
    if kind not in _DISTRIBUTIONS:
        raise ConfigError(f"{field}.distribution", kind,
                          f"allowed: {', '.join(_DISTRIBUTIONS)}", source)
    reject_unknown_keys(values, _DISTRIBUTIONS[kind], f"{field}.", source)

    def get(key: str, **bounds: Any) -> float:
        if key not in values:
            raise ConfigError(f"{field}.{key}", None, f"a {kind} distribution needs {key}",
                              source)
        return number(values[key], f"{field}.{key}", source=source, **bounds)

    parameters: dict[str, Any]
    if kind == "uniform":
        if "low" in values or "high" in values:
            if {"center", "relative", "half_width"} & set(values):
                raise ConfigError(field, values, "give low and high, or a center with "
                                  "relative or half_width", source)
            parameters = {"low": get("low"), "high": get("high")}
        else:
            centre = _centre(path, values, "center", base, field, source)
            if ("relative" in values) == ("half_width" in values):
                raise ConfigError(field, values, "a uniform distribution needs low and high, "
                                  "relative or half_width", source)
            half = (abs(centre) * get("relative", low=0.0) if "relative" in values
                    else get("half_width", low=0.0))
            parameters = {"low": centre - half, "high": centre + half}
        if parameters["high"] < parameters["low"]:
            raise ConfigError(f"{field}.high", parameters["high"],
                              f"must be >= low ({parameters['low']:g})", source)
    elif kind == "normal":
        mean = _centre(path, values, "mean", base, field, source)
        if ("std" in values) == ("relative" in values):
            raise ConfigError(field, values, "a normal distribution needs std or relative",
                              source)
        std = (get("std", low=0.0) if "std" in values
               else abs(mean) * get("relative", low=0.0))
        parameters = {"mean": mean, "std": std}
    elif kind == "loguniform":
        parameters = {"low": get("low", low=0.0, low_inclusive=False),
                      "high": get("high", low=0.0, low_inclusive=False)}
        if parameters["high"] < parameters["low"]:
            raise ConfigError(f"{field}.high", values["high"],
                              f"must be >= low ({parameters['low']:g})", source)
    elif kind == "integers":
        low = integer(values.get("low"), f"{field}.low", source=source)
        high = integer(values.get("high"), f"{field}.high", low=low, source=source)
        parameters = {"low": low, "high": high}
    else:
        choices = values.get("values")
        if not isinstance(choices, list) or not choices:
            raise ConfigError(f"{field}.values", choices, "must be a non-empty array", source)
        parameters = {"values": tuple(choices)}
    return Distribution(path, kind, parameters)


# --- resolving ------------------------------------------------------------------------------


def set_path(scenario: dict[str, Any], path: str, value: Any, field: str,
             source: str | None) -> None:
    """Set ``value`` at the dotted ``path`` of the scenario table ``scenario`` (in place)."""
    parts = path.split(".")
    if len(parts) > 1 and parts[0] in _KIND_TABLES and parts[0] not in scenario:
        raise ConfigError(field, value, f"the base [scenario] has no {parts[0]} table to change "
                          f"a field of: write the {parts[0]} (with its kind) there, or make "
                          f"the whole {parts[0]} table the axis", source)
    node = scenario
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            raise ConfigError(field, value, f"{'.'.join(parts[:depth + 1])} is not a table",
                              source)
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def _apply(base: Mapping[str, Any], axes: Mapping[str, Any], source: str | None,
           where: Mapping[str, str]) -> dict[str, Any]:
    scenario = copy.deepcopy(dict(base))
    for path, value in axes.items():
        set_path(scenario, path, value, where[path], source)
    return scenario


def _check_axes(spec: SweepSpec) -> None:
    """Each axis's values (every grid value; a distribution's bounds, mean or choices) with
    every other axis at its first value: a bad path or value is reported at the axis
    (``grid.<path>`` / ``monte_carlo.axes.<path>``) before the full plan is built."""
    first: dict[str, Any] = {axis.path: axis.values[0] for axis in spec.grid}
    where = {axis.path: f"grid.{axis.path}" for axis in spec.grid}
    if spec.monte_carlo is not None:
        first.update(spec.monte_carlo.draws()[0])
        where.update({a.path: f"monte_carlo.axes.{a.path}" for a in spec.monte_carlo.axes})
    checks: list[tuple[str, str, Any]] = []
    for axis in spec.grid:
        checks.extend((f"grid.{axis.path}", axis.path, value) for value in axis.values)
    if spec.monte_carlo is not None:
        for axis in spec.monte_carlo.axes:
            if axis.kind == "choice":
                checks.extend((f"monte_carlo.axes.{axis.path}", axis.path, value)
                              for value in axis.parameters["values"])
            elif axis.kind in ("uniform", "loguniform", "integers"):
                checks.extend((f"monte_carlo.axes.{axis.path}", axis.path, axis.parameters[k])
                              for k in ("low", "high"))
            else:
                checks.append((f"monte_carlo.axes.{axis.path}", axis.path,
                               axis.parameters["mean"]))
    first_table = _apply(spec.base, first, spec.source, where)
    try:
        scenario_from_mapping(first_table, spec.source, spec.name)
    except ConfigError as error:
        raise ConfigError(f"the first run (every axis at its first value): {error.field}",
                          error.value, error.allowed, spec.source) from None
    for field, path, value in checks:
        scenario = _apply(spec.base, {**first, path: value}, spec.source, where)
        try:
            scenario_from_mapping(scenario, spec.source, spec.name)
        except ConfigError as error:
            raise ConfigError(f"{field}: {error.field}", error.value, error.allowed,
                              spec.source) from None


def run_count(spec: SweepSpec) -> int:
    """Grid points x samples x rates x controllers."""
    points = math.prod(len(axis.values) for axis in spec.grid)
    samples = spec.monte_carlo.samples if spec.monte_carlo else 1
    return points * samples * len(spec.rates_hz) * len(spec.controllers)


def _label(point: int, points: int, sample: int, samples: int | None) -> str:
    parts = []
    if points > 1:
        parts.append(f"p{point:0{len(str(points - 1))}d}")
    if samples is not None:
        parts.append(f"s{sample:0{len(str(samples - 1))}d}")
    return "-".join(parts) or "base"


def plan_sweep(spec: SweepSpec, version: Mapping[str, str]) -> list[PlannedRun]:
    """Every run of ``spec`` in table order (point, sample, rate, controller), each scenario
    built and validated; ``version`` is the code version the keys are made with."""
    grid_points = list(itertools.product(*(axis.values for axis in spec.grid)))
    points = len(grid_points)
    draws = spec.monte_carlo.draws() if spec.monte_carlo else [{}]
    samples = spec.monte_carlo.samples if spec.monte_carlo else None
    where = {axis.path: f"grid.{axis.path}" for axis in spec.grid}
    if spec.monte_carlo is not None:
        where.update({a.path: f"monte_carlo.axes.{a.path}" for a in spec.monte_carlo.axes})
    runs: list[PlannedRun] = []
    for point, values in enumerate(grid_points):
        for sample, draw in enumerate(draws):
            axes = {**dict(zip((a.path for a in spec.grid), values, strict=True)), **draw}
            label = _label(point, points, sample, samples)
            scenario_table = _apply(spec.base, axes, spec.source, where)
            try:
                scenario = scenario_from_mapping(scenario_table, spec.source, spec.name)
            except ConfigError as error:
                raise ConfigError(f"run {label}: {error.field}", error.value, error.allowed,
                                  spec.source) from None
            resolved = flatten_scenario(scenario)
            for rate in spec.rates_hz:
                shared = scenario_key(resolved, rate)
                estimate = estimate_run_s(scenario.duration_s, rate)
                for controller in spec.controllers:
                    sensors = spec.sensor_path and controller != REFERENCE_CONTROLLER
                    key = run_key(keyed_scenario(resolved, sensors), controller, rate, version)
                    runs.append(PlannedRun(
                        label=label, point=point, sample=sample, axes=axes,
                        resolved=resolved, scenario_key=shared,
                        spec=RunSpec(key=key, scenario=scenario_table, controller=controller,
                                     rate_hz=rate, name=spec.name,
                                     estimated_s=estimate * (SENSOR_PATH_COST if sensors
                                                             else 1.0),
                                     sensor_path=sensors),
                    ))
    return runs


def ordered_unique(values: Sequence[Any]) -> list[Any]:
    """``values`` without repeats, first occurrence kept."""
    return list(dict.fromkeys(values))
