"""Compiled builds of the offline loop's hot modules, and the guard that never runs a stale one.

The controllers, the closed loop, the plant stepper and the road and load profiles are plain,
type-annotated Python. ``scripts/build_native.py`` (run by ``scripts/setup.sh``, so by the test
command and CI) compiles :data:`COMPILED_MODULES` with mypyc into C extension modules beside
their sources: the same code and the same floats (every operation is the same IEEE operation on
the same operands; ``tests/test_native.py`` compares compiled and pure runs of every controller
bit for bit), without the interpreter's cost per operation. Without a C compiler or mypy, or
with ``PNEUSUS_HIL_PURE_PYTHON=1``, everything runs from source, as before.

Data classes in those modules stay plain Python classes (``mypyc_attr(native_class=False)``:
they are pickled and validated as before, their methods compiled), but for those read every
period: the road and load profiles (the plant's period calls them nine times a period), the
controllers' nominal model and the sky-hook settings. They are native and pickle as their
fields (:class:`pneusus_hil.data_classes.PickledByFields`); a native class cannot be
monkeypatched. Where the daemon's modules take whatever they are given and count it (the
safety gate's request), the parameter is typed ``Any``, so that a compiled signature does not
raise where the source counts. The model-based estimator is compiled since its filter step
is plain float arithmetic instead of numpy's calls on a 17 x 20 matrix (a native class: wrap
an instance in a proxy, or subclass it, to change what it does in a test). The plants'
periods are compiled from their traced equations (:mod:`plant_emulator.compiled_periods`).

Python imports an extension module before a source file of the same name, so an edited source
would lose to its old build. :func:`install` (run when :mod:`pneusus_hil` is imported) compares
every compiled module's source with the SHA-256 recorded in :data:`MANIFEST_NAME` when it was
built; unless all of them match, it makes every one of them load from source, and says so once
on stderr. All or none: a compiled module calls the other compiled modules' classes directly, so
a mixture would hold two versions of a class.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

COMPILED_MODULES: tuple[str, ...] = (
    "pneusus_hil.data_classes",
    "pneusus_hil.control.parameters",
    "pneusus_hil.control.base",
    "pneusus_hil.control.saturation",
    "pneusus_hil.control.nussbaum",
    "pneusus_hil.control.levant",
    "pneusus_hil.control.rbf",
    "pneusus_hil.control.funnel",
    "pneusus_hil.control.balance",
    "pneusus_hil.control.reference.base",
    "pneusus_hil.control.reference.simple",
    "pneusus_hil.control.reference.road_following",
    "pneusus_hil.control.passive",
    "pneusus_hil.control.backstepping",
    "pneusus_hil.control.cfc",
    "pneusus_hil.control.ppf",
    "pneusus_hil.control.proposed",
    "pneusus_hil.control.proposed_road",
    "pneusus_hil.control.skyhook",
    "pneusus_hil.control.lqr",
    "pneusus_hil.sim.closed_loop",
    "plant_emulator.stepper",
    "plant_emulator.road",
    "plant_emulator.profiles",
    # The daemon's per-frame path beside the controllers (issue 12, item 6).
    "pneusus_hil.can.fast_path",
    "pneusus_hil.estimation.velocity",
    "pneusus_hil.estimation.mass",
    "pneusus_hil.estimation.model_step",
    "pneusus_hil.estimation.model_based",
    "pneusus_hil.daemon.safety_gate",
)
"""The modules ``scripts/build_native.py`` compiles (mypyc needs each to type-check:
``[tool.mypy]`` in ``pyproject.toml``)."""

PURE_PYTHON_VARIABLE = "PNEUSUS_HIL_PURE_PYTHON"
"""Set to anything but ``""`` or ``"0"``: load every module from source."""

MANIFEST_NAME = "native-build.json"
"""Written beside this module by the build: ``{"modules": {name: sha256 of its source}, ...}``."""

ROOT = Path(__file__).resolve().parent.parent
"""The directory that holds the ``pneusus_hil`` and ``plant_emulator`` packages."""

_status = "pure: not checked"
_decided = False


def source_path(module: str) -> Path:
    """The source file of ``module`` (a dotted name under :data:`ROOT`)."""
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_digest(module: str) -> str:
    """SHA-256 (hex) of ``module``'s source file."""
    return hashlib.sha256(source_path(module).read_bytes()).hexdigest()


def manifest_path() -> Path:
    """Where the build records what it compiled."""
    return Path(__file__).resolve().with_name(MANIFEST_NAME)


def built_extensions(modules: Sequence[str] = COMPILED_MODULES) -> list[Path]:
    """The extension-module files of ``modules`` that exist beside their sources."""
    found: list[Path] = []
    for module in modules:
        source = source_path(module)
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            candidate = source.with_suffix(suffix)
            if candidate.exists():
                found.append(candidate)
    return found


def _build_record() -> dict[str, Any] | None:
    """The build record (None when there is none or it cannot be read)."""
    try:
        record = json.loads(manifest_path().read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("modules"), dict):
        return None
    return record


def _strays(record: dict[str, Any], modules: Sequence[str]) -> list[str]:
    generated = record.get("generated", [])
    named = set(modules) | set(generated if isinstance(generated, list) else [])
    return [module for module in record["modules"]
            if module not in named and built_extensions([module])]


def stray_modules(modules: Sequence[str] = COMPILED_MODULES) -> list[str]:
    """Modules a recorded build compiled that ``modules`` no longer names and whose extension
    module is still beside its source (a checkout that dropped one from the list): Python
    would import that old build ahead of the source. The build's generated modules (recorded
    as ``generated``) are not strays."""
    record = _build_record()
    return [] if record is None else _strays(record, modules)


def stale_reason(modules: Sequence[str] = COMPILED_MODULES) -> str | None:
    """Why the compiled modules must not run (None: every one is built from today's source
    and the build compiled no module that ``modules`` no longer names)."""
    record = _build_record()
    if record is None:
        return "no build record"
    recorded = record["modules"]
    for module in modules:
        try:
            digest = source_digest(module)
        except OSError:
            return f"{module} has no source"
        if recorded.get(module) != digest:
            return f"{module} changed since it was compiled"
    if len(built_extensions(modules)) != len(modules):
        return "some compiled modules are missing"
    strays = _strays(record, modules)
    if strays:
        return f"{strays[0]} was compiled but is no longer one of the compiled modules"
    return None


def status() -> str:
    """``"compiled"`` when the compiled modules run, else ``"pure: <why>"``."""
    return _status


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Finds the compiled modules' sources, ahead of their extension modules."""

    def __init__(self, modules: Sequence[str]) -> None:
        self.modules = frozenset(modules)

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in self.modules:
            return None
        return importlib.util.spec_from_file_location(fullname, source_path(fullname))


def install() -> str:
    """Decide once per process whether the compiled modules run; returns :func:`status`.

    Run before any of :data:`COMPILED_MODULES` is imported (``pneusus_hil/__init__.py``).
    """
    global _status, _decided
    if _decided:
        return _status
    _decided = True
    reason: str | None
    strays = stray_modules()
    if os.environ.get(PURE_PYTHON_VARIABLE, "") not in ("", "0"):
        reason = f"{PURE_PYTHON_VARIABLE} is set"
    elif not built_extensions() and not strays:
        reason = "not built"
    else:
        reason = stale_reason()
        if reason is not None:
            print(f"pneusus-hil: the compiled modules are out of date ({reason}); running "
                  f"from source (slower). Rebuild with: python scripts/build_native.py",
                  file=sys.stderr)
    if reason is None:
        _status = "compiled"
        return _status
    _status = f"pure: {reason}"
    if built_extensions() or strays:  # the sources must win over the extension modules
        sys.meta_path.insert(0, _SourceFirst((*COMPILED_MODULES, *strays)))
    return _status
