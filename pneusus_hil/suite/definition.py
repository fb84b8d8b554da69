"""What a road suite runs: road cases as scenario specs, built in or read from a TOML file.

A :class:`RoadCase` is a *description*, not a built scenario: a plain table in the schema of a
scenario file (``base``, ``duration_s``, ``plant``, ``road``, ``mass``, ``initial_state``,
``controller``; see ``scenarios/example.toml``), so that a job (case + controller + rate) is
small and picklable and builds its scenario (and its random road) where it runs.

The built-in suite (:func:`builtin_suite`):

* ``paper``: Section IV, 0.02 m 1 Hz sine road, m_s = 550 + 100 sin(pi t), x1(0) = 0.05 m,
  P(0) = 0.5e5 Pa, 10 s.
* ``mass-step``: the paper's road and initial state with a +150 kg step, m_s = 550 kg until 1 s
  and 700 kg from then on, 10 s. The plant has no gravity term (states are deviations from the
  static equilibrium), so the step changes the inertia and the controllers' x5 scaling, not
  the static load; the paper's road keeps the loop excited while it happens.
* ``weak-valve``: the paper scenario with 30 % less valve flow in the plant
  (0.00105 kg/(s V)); the controllers keep assuming 0.0015.
* ``bump-<h>cm-<L>m-<V>ms``: (1 - cos) bumps of height h in {2, 5, 8} cm, length L in
  {2, 5, 10} m, crossed at V in {5, 10, 20} m/s from t = 1 s; constant 550 kg; start at the
  static equilibrium (every state 0, P(0) = 0, so the KPIs measure the bump and not the paper's
  initial pressure step); duration 1 s + L/V + 3 s, at least 5 s. Groups ``bump-<h>cm``.
* ``iso8608-<class>-<V>ms-s<seed>``: ISO 8608 classes A-D at 10, 20 and 30 m/s, seeds 1-3,
  10 s, constant 550 kg, static equilibrium start. Groups ``iso8608-<class>``.

``--quick`` (:func:`quick_suite`) keeps one road of every kind with short durations.

**The plant** (``plant``: ``paper``, the default, or ``physical``; :data:`PLANT_MODELS`). Every
built-in suite exists on both plants: :data:`BUILTIN_SUITES` names ``builtin`` and ``quick``
(the paper plant, the reference) and ``builtin-physical`` and ``quick-physical`` (the same
roads, names and groups on the physical corner: ``pneusus-hil suite --suite builtin-physical``).
On the physical corner the roads, loads and starts mean the same in the controllers' design
coordinates (the static equilibrium start is the corner at rest under 550 kg), but the physics
differ: ``mass-step`` is a real static load step there (150 kg more need 3.1 bar more to hold
the ride height, so the body sags until the valve has filled the bellow), and ``weak-valve`` is
a valve of 30 % less sonic conductance (``valve_sonic_conductance_m3_s_pa``, 30 % less flow).
A suite file chooses the plant with a top-level ``plant = "physical"`` (every case and grid),
``plant`` in a ``[[bump_grid]]`` / ``[[iso8608_grid]]``, or per case through the scenario schema
(``plant = { model = "physical" }``).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plant_emulator.scenario import PLANT_MODELS
from pneusus_hil.config import (
    choice,
    integer,
    load_toml,
    number,
    reject_unknown_keys,
    table,
    text,
)
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.scenario import Scenario, scenario_from_mapping

PAPER_VALVE_FLOW_GAIN_KG_S_V = 0.0015
WEAK_VALVE_FLOW_GAIN_KG_S_V = 0.7 * PAPER_VALVE_FLOW_GAIN_KG_S_V
PHYSICAL_VALVE_SONIC_CONDUCTANCE_M3_S_PA = 1.65e-8
"""The physical corner's valve (ISO 6358 C of each path, its default)."""
WEAK_VALVE_SONIC_CONDUCTANCE_M3_S_PA = 0.7 * PHYSICAL_VALVE_SONIC_CONDUCTANCE_M3_S_PA
BUMP_HEIGHTS_M: tuple[float, ...] = (0.02, 0.05, 0.08)
BUMP_LENGTHS_M: tuple[float, ...] = (2.0, 5.0, 10.0)
BUMP_SPEEDS_M_S: tuple[float, ...] = (5.0, 10.0, 20.0)
ISO_CLASSES: tuple[str, ...] = ("A", "B", "C", "D")
ISO_SPEEDS_M_S: tuple[float, ...] = (10.0, 20.0, 30.0)
ISO_SEEDS: tuple[int, ...] = (1, 2, 3)

_BUMP_START_S = 1.0
_BUMP_SETTLE_S = 3.0
_BUMP_MINIMUM_DURATION_S = 5.0
_ISO_DURATION_S = 10.0
_CONSTANT_MASS = {"kind": "constant", "value_kg": 550.0}
_STATIC_EQUILIBRIUM = {
    "body_height_m": 0.0,
    "body_velocity_m_s": 0.0,
    "wheel_height_m": 0.0,
    "wheel_velocity_m_s": 0.0,
    "bellow_pressure_pa": 0.0,
}


@dataclass(frozen=True)
class RoadCase:
    """One road of a suite.

    Attributes:
        name: unique identifier (file names, tables, the heat map's rows).
        group: the road group the summary aggregates over (``bump-5cm``, ``iso8608-C``, ...).
        spec: a scenario table in the scenario-file schema (plain dicts, numbers and strings).
    """

    name: str
    group: str
    spec: Mapping[str, Any]

    def scenario(self, source: str | None = None) -> Scenario:
        """Build the scenario (validated; a bad field is a ConfigError naming this case)."""
        try:
            return scenario_from_mapping(dict(self.spec), source, self.name)
        except ConfigError as error:
            raise ConfigError(
                f"case {self.name!r}: {error.field}", error.value, error.allowed, source
            ) from None


@dataclass(frozen=True)
class SuiteDefinition:
    """A named list of road cases, optionally with its own controllers and rates.

    Attributes:
        name: the suite's name (report titles).
        cases: the roads, in report order; names are unique.
        controllers: controllers to run when the command line does not say (None: the CLI's
            default).
        rates_hz: control rates in Hz when the command line does not say (None: the CLI's).
    """

    name: str
    cases: tuple[RoadCase, ...]
    controllers: tuple[str, ...] | None = None
    rates_hz: tuple[float, ...] | None = None


def _length_text(value_m: float) -> str:
    return f"{value_m:g}"


def _plant_table(plant: str, **fields: float) -> dict[str, Any]:
    """The ``plant`` table of a case on ``plant`` (empty on the paper plant without fields)."""
    if plant not in PLANT_MODELS:
        raise ValueError(f"plant must be one of {', '.join(PLANT_MODELS)}, not {plant!r}")
    return {**({"model": plant} if plant != "paper" else {}), **fields}


def _with_plant(spec: dict[str, Any], plant: str) -> dict[str, Any]:
    table = _plant_table(plant)
    return {**spec, "plant": table} if table else spec


def bump_case(
    height_m: float,
    length_m: float,
    speed_m_s: float,
    start_time_s: float = _BUMP_START_S,
    duration_s: float | None = None,
    plant: str = "paper",
) -> RoadCase:
    """A cosine bump on a constant 550 kg car that starts at the static equilibrium, on
    ``plant``."""
    if duration_s is None:
        duration_s = max(
            _BUMP_MINIMUM_DURATION_S, start_time_s + length_m / speed_m_s + _BUMP_SETTLE_S
        )
    centimetres = _length_text(round(100.0 * abs(height_m), 6))
    kind = "pothole" if height_m < 0.0 else "bump"
    return RoadCase(
        name=f"{kind}-{centimetres}cm-{_length_text(length_m)}m-{_length_text(speed_m_s)}ms",
        group=f"{kind}-{centimetres}cm",
        spec=_with_plant({
            "base": "bump",
            "duration_s": duration_s,
            "road": {
                "kind": "bump",
                "amplitude_m": height_m,
                "length_m": length_m,
                "speed_m_s": speed_m_s,
                "start_time_s": start_time_s,
            },
            "mass": dict(_CONSTANT_MASS),
            "initial_state": dict(_STATIC_EQUILIBRIUM),
        }, plant),
    )


def iso8608_case(
    road_class: str, speed_m_s: float, seed: int, duration_s: float = _ISO_DURATION_S,
    plant: str = "paper",
) -> RoadCase:
    """An ISO 8608 road on a constant 550 kg car that starts at the static equilibrium, on
    ``plant``."""
    return RoadCase(
        name=f"iso8608-{road_class}-{_length_text(speed_m_s)}ms-s{seed}",
        group=f"iso8608-{road_class}",
        spec=_with_plant({
            "base": "iso8608-c",
            "duration_s": duration_s,
            "road": {
                "kind": "iso8608",
                "road_class": road_class,
                "speed_m_s": speed_m_s,
                "seed": seed,
            },
            "mass": dict(_CONSTANT_MASS),
            "initial_state": dict(_STATIC_EQUILIBRIUM),
        }, plant),
    )


def paper_cases(duration_s: float = 10.0, plant: str = "paper") -> tuple[RoadCase, ...]:
    """The paper scenario, its +150 kg mass step and its 30 %-weaker valve, on ``plant``."""
    weak = (_plant_table(plant, valve_sonic_conductance_m3_s_pa=
                         WEAK_VALVE_SONIC_CONDUCTANCE_M3_S_PA) if plant == "physical"
            else _plant_table(plant, valve_flow_gain_kg_s_v=WEAK_VALVE_FLOW_GAIN_KG_S_V))
    return (
        RoadCase("paper", "paper", _with_plant({"base": "paper", "duration_s": duration_s},
                                               plant)),
        RoadCase(
            "mass-step",
            "mass-step",
            _with_plant({
                "base": "paper",
                "duration_s": duration_s,
                "mass": {"kind": "step", "initial_kg": 550.0, "final_kg": 700.0,
                         "step_time_s": 1.0},
            }, plant),
        ),
        RoadCase(
            "weak-valve",
            "weak-valve",
            {
                "base": "paper",
                "duration_s": duration_s,
                "plant": weak,
            },
        ),
    )


def builtin_suite(plant: str = "paper") -> SuiteDefinition:
    """The full road suite of the module docstring (66 roads) on ``plant``."""
    bumps = tuple(
        bump_case(height, length, speed, plant=plant)
        for height, length, speed in itertools.product(
            BUMP_HEIGHTS_M, BUMP_LENGTHS_M, BUMP_SPEEDS_M_S
        )
    )
    roads = tuple(
        iso8608_case(road_class, speed, seed, plant=plant)
        for road_class, speed, seed in itertools.product(ISO_CLASSES, ISO_SPEEDS_M_S, ISO_SEEDS)
    )
    return SuiteDefinition(_suite_name("builtin", plant),
                           (*paper_cases(plant=plant), *bumps, *roads))


def quick_suite(plant: str = "paper") -> SuiteDefinition:
    """One road of every kind, short: paper, mass step, weak valve (2 s), a 5 cm x 5 m bump
    at 10 m/s (3 s) and ISO class C at 20 m/s (2 s), on ``plant``."""
    return SuiteDefinition(
        _suite_name("quick", plant),
        (
            *paper_cases(duration_s=2.0, plant=plant),
            bump_case(0.05, 5.0, 10.0, duration_s=3.0, plant=plant),
            iso8608_case("C", 20.0, 1, duration_s=2.0, plant=plant),
        ),
    )


def _suite_name(name: str, plant: str) -> str:
    return name if plant == "paper" else f"{name}-{plant}"


BUILTIN_SUITES = {
    "builtin": builtin_suite,
    "quick": quick_suite,
    "builtin-physical": lambda: builtin_suite("physical"),
    "quick-physical": lambda: quick_suite("physical"),
}
"""Built-in suites by name; :func:`load_suite` takes these names as well as a file."""


# --- TOML -----------------------------------------------------------------------------------

_TOP_LEVEL = ("name", "controllers", "rates_hz", "plant", "defaults", "case", "bump_grid",
              "iso8608_grid")
_BUMP_GRID = ("heights_m", "lengths_m", "speeds_m_s", "start_time_s", "duration_s", "plant")
_ISO_GRID = ("classes", "speeds_m_s", "seeds", "duration_s", "plant")


def load_suite(path: str | Path) -> SuiteDefinition:
    """A built-in suite by name (:data:`BUILTIN_SUITES`), or read a suite TOML file (schema in
    ``scenarios/suite-example.toml``).

    ``[defaults]`` is merged under every ``[[case]]`` (see :func:`_merged`); ``[[bump_grid]]``
    and ``[[iso8608_grid]]`` expand to the built-in suite's bump and ISO cases. A top-level
    ``plant`` (``paper`` or ``physical``) is the plant of every case that does not name its
    own ``plant.model`` and of every grid without its own ``plant``. Every case is built once
    here so that any bad field is reported now, as one ConfigError naming the file, the case,
    the field, the value and what is allowed.
    """
    if str(path) in BUILTIN_SUITES:
        return BUILTIN_SUITES[str(path)]()
    source = str(path)
    values = load_toml(path)
    reject_unknown_keys(values, _TOP_LEVEL, "", source)
    name = text(values.get("name", Path(path).stem), "name", source)
    plant = choice(values.get("plant", "paper"), "plant", PLANT_MODELS, source)
    defaults = dict(table(values.get("defaults", {}), "defaults", source))
    cases: list[RoadCase] = []
    for index, raw in enumerate(_array_of_tables(values, "case", source)):
        prefix = f"case[{index}]."
        raw = dict(raw)
        case_name = text(raw.pop("name", None), f"{prefix}name", source)
        group = text(raw.pop("group", "custom"), f"{prefix}group", source)
        raw["name"] = case_name
        cases.append(RoadCase(case_name, group, _on_plant(_merged(defaults, raw), plant)))
    for index, raw in enumerate(_array_of_tables(values, "bump_grid", source)):
        cases.extend(_bump_grid(raw, f"bump_grid[{index}].", source, plant))
    for index, raw in enumerate(_array_of_tables(values, "iso8608_grid", source)):
        cases.extend(_iso_grid(raw, f"iso8608_grid[{index}].", source, plant))
    if not cases:
        raise ConfigError("case", [], "a suite needs at least one [[case]], [[bump_grid]] or "
                          "[[iso8608_grid]]", source)
    seen: set[str] = set()
    for case in cases:
        if case.name in seen:
            raise ConfigError("case.name", case.name, "must be unique in the suite", source)
        seen.add(case.name)
        case.scenario(source)
    return SuiteDefinition(
        name=name,
        cases=tuple(cases),
        controllers=_controllers(values, source),
        rates_hz=_rates(values, source),
    )


def _array_of_tables(values: Mapping[str, Any], key: str, source: str) -> list[Mapping]:
    raw = values.get(key, [])
    if not isinstance(raw, list):
        raise ConfigError(key, raw, f"must be an array of tables ([[{key}]])", source)
    return [table(item, f"{key}[{index}]", source) for index, item in enumerate(raw)]


def _on_plant(spec: dict[str, Any], plant: str) -> dict[str, Any]:
    """``spec`` with ``plant.model`` = ``plant`` unless it names its own (or the plant is the
    paper's, the scenario schema's default)."""
    if plant == "paper":
        return spec
    current = spec.get("plant", {})
    if isinstance(current, Mapping) and "model" not in current:
        return {**spec, "plant": {"model": plant, **current}}
    return spec


def _merged(defaults: Mapping[str, Any], case: Mapping[str, Any]) -> dict[str, Any]:
    """``defaults`` under ``case``; tables present in both are merged one level deep, except
    that a table with a different ``kind`` (another road or mass profile) replaces it."""
    result = dict(defaults)
    for key, value in case.items():
        default = result.get(key)
        if (
            isinstance(value, Mapping)
            and isinstance(default, Mapping)
            and value.get("kind", default.get("kind")) == default.get("kind")
        ):
            result[key] = {**default, **value}
        else:
            result[key] = value
    return result


def _list(values: Mapping[str, Any], key: str, prefix: str, source: str) -> list[Any]:
    raw = values.get(key)
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{prefix}{key}", raw, "must be a non-empty array", source)
    return raw


def _grid_plant(values: Mapping[str, Any], prefix: str, source: str, plant: str) -> str:
    return choice(values.get("plant", plant), f"{prefix}plant", PLANT_MODELS, source)


def _bump_grid(values: Mapping[str, Any], prefix: str, source: str,
               plant: str = "paper") -> list[RoadCase]:
    reject_unknown_keys(values, _BUMP_GRID, prefix, source)
    plant = _grid_plant(values, prefix, source, plant)
    heights = [number(v, f"{prefix}heights_m", low=-0.5, high=0.5, source=source)
               for v in _list(values, "heights_m", prefix, source)]
    lengths = [number(v, f"{prefix}lengths_m", low=0.01, high=100.0, source=source)
               for v in _list(values, "lengths_m", prefix, source)]
    speeds = [number(v, f"{prefix}speeds_m_s", low=0.01, high=100.0, source=source)
              for v in _list(values, "speeds_m_s", prefix, source)]
    start = number(values.get("start_time_s", _BUMP_START_S), f"{prefix}start_time_s",
                   low=0.0, high=3600.0, source=source)
    duration = None
    if "duration_s" in values:
        duration = number(values["duration_s"], f"{prefix}duration_s", low=0.01, high=3600.0,
                          source=source)
    return [bump_case(h, length, v, start, duration, plant)
            for h, length, v in itertools.product(heights, lengths, speeds)]


def _iso_grid(values: Mapping[str, Any], prefix: str, source: str,
              plant: str = "paper") -> list[RoadCase]:
    reject_unknown_keys(values, _ISO_GRID, prefix, source)
    plant = _grid_plant(values, prefix, source, plant)
    classes = _list(values, "classes", prefix, source)
    for road_class in classes:
        if road_class not in ("A", "B", "C", "D", "E"):
            raise ConfigError(f"{prefix}classes", road_class, "allowed: A, B, C, D, E", source)
    speeds = [number(v, f"{prefix}speeds_m_s", low=0.5, high=70.0, source=source)
              for v in _list(values, "speeds_m_s", prefix, source)]
    seeds = [integer(v, f"{prefix}seeds", low=0, high=2**31, source=source)
             for v in _list(values, "seeds", prefix, source)]
    duration = number(values.get("duration_s", _ISO_DURATION_S), f"{prefix}duration_s",
                      low=0.01, high=3600.0, source=source)
    return [
        iso8608_case(c, v, s, duration, plant)
        for c, v, s in itertools.product(classes, speeds, seeds)
    ]


def _controllers(values: Mapping[str, Any], source: str) -> tuple[str, ...] | None:
    from pneusus_hil.control.registry import CONTROLLER_NAMES

    if "controllers" not in values:
        return None
    names = _list(values, "controllers", "", source)
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}",
                              source)
    return tuple(names)


def _rates(values: Mapping[str, Any], source: str) -> tuple[float, ...] | None:
    from pneusus_hil.sim.closed_loop import MAXIMUM_RATE_HZ, MINIMUM_RATE_HZ

    if "rates_hz" not in values:
        return None
    return tuple(
        number(v, "rates_hz", low=MINIMUM_RATE_HZ, high=MAXIMUM_RATE_HZ, source=source)
        for v in _list(values, "rates_hz", "", source)
    )
