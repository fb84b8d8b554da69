"""What a run *is*: its resolved specification, flattened, and the code version it runs on.

A run's result is stored under :func:`run_key`, the SHA-256 of a canonical JSON document of

* every field of the **resolved** scenario (:func:`flatten_scenario`: the built
  :class:`~pneusus_hil.sim.scenario.Scenario` after the base scenario's defaults are filled in,
  so a changed default of a built-in scenario changes the key; the scenario's ``name`` is a
  label and is left out),
* the controller name and the control rate in Hz,
* the code version (:func:`code_version`): the package version, a SHA-256 over the source
  files that affect a run's numbers (:data:`RESULT_SOURCES`) and the versions of the numeric
  libraries they call (numpy, scipy, python-control).

Two runs with the same key compute the same numbers, so a stored result is reused; editing any
file in :data:`RESULT_SOURCES` (the plant, the controllers, the offline loop, the KPIs, the
scenario schema or :mod:`pneusus_hil.sweep.run`) makes every key new. Files that only present
results (CLI, reports, the sweep's own table and summary) are deliberately not part of it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from plant_emulator.profiles import ConstantMass, SineMass, StepMass
from plant_emulator.road import BumpRoad, FlatRoad, Iso8608Road, SineRoad, StepRoad
from plant_emulator.scenario import INITIAL_STATE_LIMITS
from pneusus_hil.sim.scenario import Scenario

PACKAGE_NAME = "pneusus-hil"

#: Source files and folders (relative to the repository root, i.e. the parent of the
#: ``pneusus_hil`` and ``plant_emulator`` packages) whose content changes a run's numbers.
RESULT_SOURCES: tuple[str, ...] = (
    "plant_emulator",
    "pneusus_hil/control",
    "pneusus_hil/sim",
    "pneusus_hil/analysis",
    "pneusus_hil/estimation",
    "pneusus_hil/config.py",
    "pneusus_hil/sweep/run.py",
)

#: Libraries whose version is part of the code version (they compute the numbers).
NUMERIC_LIBRARIES: tuple[str, ...] = ("numpy", "scipy", "control")

_ROAD_KINDS: dict[type, str] = {
    SineRoad: "sine", FlatRoad: "flat", BumpRoad: "bump", StepRoad: "step",
    Iso8608Road: "iso8608",
}
_MASS_KINDS: dict[type, str] = {ConstantMass: "constant", SineMass: "sine", StepMass: "step"}


def _source_root() -> Path:
    return Path(__file__).resolve().parents[2]


def _source_files(root: Path) -> list[Path]:
    files: list[Path] = []
    for entry in RESULT_SOURCES:
        path = root / entry
        if path.is_dir():
            files.extend(sorted(path.rglob("*.py")))
        elif path.is_file():
            files.append(path)
        else:
            raise FileNotFoundError(f"a result source is missing: {path}")
    return files


def source_hash(root: Path | None = None) -> str:
    """SHA-256 (hex) over the relative path and content of every file of
    :data:`RESULT_SOURCES`, in sorted order."""
    root = _source_root() if root is None else root
    digest = hashlib.sha256()
    for path in sorted(_source_files(root), key=lambda p: p.relative_to(root).as_posix()):
        relative = path.relative_to(root).as_posix().encode()
        content = path.read_bytes()
        digest.update(len(relative).to_bytes(4, "big") + relative)
        digest.update(len(content).to_bytes(8, "big") + content)
    return digest.hexdigest()


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


@functools.cache
def code_version() -> dict[str, str]:
    """``{"package": version, "sources": sha256, numpy/scipy/control: version}`` of this
    process (computed once per process; a worker computes its own and compares)."""
    return {
        "package": _version(PACKAGE_NAME),
        "sources": source_hash(),
        **{name: _version(name) for name in NUMERIC_LIBRARIES},
    }


def code_version_text(version: Mapping[str, str]) -> str:
    """``pneusus-hil 0.1.0 (sources 1a2b3c4d5e6f; numpy ..., scipy ..., control ...)``."""
    libraries = ", ".join(f"{name} {version.get(name, '?')}" for name in NUMERIC_LIBRARIES)
    return (f"{PACKAGE_NAME} {version.get('package', '?')} "
            f"(sources {version.get('sources', '?')[:12]}; {libraries})")


def _plain(value: Any) -> Any:
    """JSON-safe: tuples to lists, non-finite floats to strings ("inf", "nan")."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, tuple | list):
        return [_plain(item) for item in value]
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.init}
    return value


def _flatten_dataclass(value: Any, prefix: str, into: dict[str, Any]) -> None:
    for item in dataclasses.fields(value):
        if not item.init:
            continue
        field_value = getattr(value, item.name)
        name = f"{prefix}{item.name}"
        if dataclasses.is_dataclass(field_value) and not isinstance(field_value, type):
            _flatten_dataclass(field_value, f"{name}.", into)
        elif isinstance(field_value, tuple | list | Mapping):
            into[name] = json.dumps(_plain(field_value), sort_keys=True)
        else:
            into[name] = field_value


def flatten_scenario(scenario: Scenario) -> dict[str, Any]:
    """Every resolved field of ``scenario`` by its dotted path in the scenario-file schema:
    ``duration_s``, ``plant.valve_flow_gain_kg_s_v``, ``road.kind``, ``road.speed_m_s``,
    ``mass.kind``, ``initial_state.body_height_m``, ``controller.performance.rho_inf_m``, ...;
    ``faults`` is one JSON text (``"[]"`` without faults). Values are str, int, float or bool.
    The scenario's ``name`` is left out (a label, not an input of the run)."""
    result: dict[str, Any] = {
        "duration_s": scenario.duration_s,
        "maximum_plant_step_s": scenario.maximum_plant_step_s,
    }
    _flatten_dataclass(scenario.plant, "plant.", result)
    result["road.kind"] = _ROAD_KINDS.get(type(scenario.road), type(scenario.road).__name__)
    _flatten_dataclass(scenario.road, "road.", result)
    result["mass.kind"] = _MASS_KINDS.get(type(scenario.mass), type(scenario.mass).__name__)
    _flatten_dataclass(scenario.mass, "mass.", result)
    for name, value in zip(INITIAL_STATE_LIMITS, scenario.initial_state, strict=True):
        result[f"initial_state.{name}"] = float(value)
    result["faults"] = json.dumps(_plain(list(scenario.faults)), sort_keys=True)
    _flatten_dataclass(scenario.controller, "controller.", result)
    known = {f.name for f in dataclasses.fields(Scenario)}
    extra = known - {"name", "duration_s", "maximum_plant_step_s", "plant", "road", "mass",
                     "initial_state", "faults", "controller"}
    for name in sorted(extra):  # fields added to the scenario later still count
        value = getattr(scenario, name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _flatten_dataclass(value, f"{name}.", result)
        else:
            result[name] = json.dumps(_plain(value), sort_keys=True)
    return result


def canonical_json(value: Any) -> str:
    """Sorted keys, no whitespace, floats as their shortest round-trip repr."""
    return json.dumps(_plain(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


def scenario_key(resolved: Mapping[str, Any], rate_hz: float) -> str:
    """Hash of a resolved scenario at a rate: the runs that share it share a passive
    reference."""
    return hashlib.sha256(
        canonical_json({"scenario": resolved, "rate_hz": float(rate_hz)}).encode()
    ).hexdigest()


def run_key(
    resolved: Mapping[str, Any], controller: str, rate_hz: float, version: Mapping[str, str]
) -> str:
    """The content hash a run's result is stored under (see the module docstring)."""
    document = {
        "scenario": resolved,
        "controller": controller,
        "rate_hz": float(rate_hz),
        "code": dict(version),
    }
    return hashlib.sha256(canonical_json(document).encode()).hexdigest()
