"""The compiled modules (pneusus_hil.native, scripts/build_native.py): the same floats as the
sources, never a stale build, and PNEUSUS_HIL_PURE_PYTHON for running from source."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pneusus_hil import native
from pneusus_hil.control.registry import CONTROLLER_NAMES as CONTROLLERS
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.scenario import bump_scenario, iso8608_scenario, paper_scenario

ROOT = Path(__file__).resolve().parent.parent

SCENARIOS = {"paper": paper_scenario, "iso8608-c": iso8608_scenario, "bump": bump_scenario}


def _series_digest(result: Any) -> str:
    """SHA-256 over a run's divergence time and every recorded column."""
    digest = hashlib.sha256(repr(result.divergence_time_s).encode())
    for column in sorted(result.series):
        digest.update(column.encode())
        digest.update(np.ascontiguousarray(result.series[column], dtype=float).tobytes())
    return digest.hexdigest()


def run_digests(rate_hz: float = 500.0, duration_s: float = 1.5) -> dict[str, str]:
    """SHA-256 over every recorded column of every controller on the three built-in
    scenarios (the bump one from 0.8 s, so it crosses the bump), keyed scenario/controller."""
    digests: dict[str, str] = {}
    for scenario_name, build in SCENARIOS.items():
        scenario = build()
        length_s = duration_s + (0.8 if scenario_name == "bump" else 0.0)
        for name in CONTROLLERS:
            result = run_closed_loop(scenario, make_controller(name, scenario.controller,
                                                               rate_hz), rate_hz, None, length_s)
            digests[f"{scenario_name}/{name}"] = _series_digest(result)
    return digests


def sensor_path_digests(rate_hz: float = 500.0, duration_s: float = 2.0) -> dict[str, str]:
    """The same over runs through the daemon's measurement path (codec, validator, the
    model-based estimator with its mass identification, the safety gate): paper and ISO C,
    three controllers, 2 s."""
    from pneusus_hil.can.codec import Codec
    from pneusus_hil.sim.hil_reference import run_hil_reference

    codec = Codec.from_dbc()
    digests: dict[str, str] = {}
    for scenario_name in ("paper", "iso8608-c"):
        for name in ("proposed_road", "lqr", "cfc"):
            result = run_hil_reference(SCENARIOS[scenario_name](), name, rate_hz, codec,
                                       duration_s)
            digests[f"{scenario_name}/{name}"] = _series_digest(result)
    return digests


def _python(code: str, pure: bool) -> subprocess.CompletedProcess[str]:
    environment = dict(os.environ)
    environment[native.PURE_PYTHON_VARIABLE] = "1" if pure else "0"
    environment["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(ROOT), environment.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=environment, cwd=ROOT, timeout=600, check=False)


def test_a_recorded_build_is_the_one_in_use() -> None:
    """Wherever the build ran (scripts/setup.sh and scripts/test.sh run it before the tests),
    the tests run the compiled modules: a build the guard refuses would leave them untested."""
    if not native.manifest_path().exists():
        pytest.skip(f"nothing compiled here ({native.status()}): no C compiler or no mypy")
    if os.environ.get(native.PURE_PYTHON_VARIABLE, "") not in ("", "0"):
        pytest.skip(f"{native.PURE_PYTHON_VARIABLE} is set: running from source on purpose")
    assert native.status() == "compiled", native.status()
    import pneusus_hil.control.proposed as proposed

    assert not proposed.__file__.endswith(".py"), proposed.__file__


def test_compiled_and_pure_runs_are_the_same_floats() -> None:
    if native.status() != "compiled":
        pytest.skip(f"the modules run from source here ({native.status()})")
    code = ("import json, tests.test_native as t, pneusus_hil.native as n; "
            "print(json.dumps([n.status(), t.run_digests()]))")
    completed = _python(code, pure=True)
    assert completed.returncode == 0, completed.stderr[-3000:]
    pure_status, pure_digests = json.loads(completed.stdout.strip().splitlines()[-1])
    assert pure_status == f"pure: {native.PURE_PYTHON_VARIABLE} is set"
    compiled = run_digests()
    assert len(compiled) == 3 * len(CONTROLLERS)
    different = sorted(key for key in compiled if compiled[key] != pure_digests[key])
    assert not different, f"compiled and pure runs differ: {different}"


def test_compiled_and_pure_sensor_paths_are_the_same_floats() -> None:
    """The daemon's modules that are compiled too (the validator, the safety gate, the
    codec's fast path) give the daemon's measurement path the same floats."""
    if native.status() != "compiled":
        pytest.skip(f"the modules run from source here ({native.status()})")
    code = ("import json, tests.test_native as t; print(json.dumps(t.sensor_path_digests()))")
    completed = _python(code, pure=True)
    assert completed.returncode == 0, completed.stderr[-3000:]
    pure_digests = json.loads(completed.stdout.strip().splitlines()[-1])
    compiled = sensor_path_digests()
    assert len(compiled) == 6
    different = sorted(key for key in compiled if compiled[key] != pure_digests[key])
    assert not different, f"compiled and pure sensor paths differ: {different}"


def test_the_variable_loads_every_module_from_source() -> None:
    code = ("import importlib, json, pneusus_hil.native as n; "
            "print(json.dumps([n.status(), [importlib.import_module(m).__file__ "
            "for m in n.COMPILED_MODULES]]))")
    completed = _python(code, pure=True)
    assert completed.returncode == 0, completed.stderr[-3000:]
    status, files = json.loads(completed.stdout.strip().splitlines()[-1])
    assert status == f"pure: {native.PURE_PYTHON_VARIABLE} is set"
    assert [Path(file).suffix for file in files] == [".py"] * len(native.COMPILED_MODULES)


def test_a_changed_source_makes_the_build_stale(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    manifest = tmp_path / native.MANIFEST_NAME
    monkeypatch.setattr(native, "manifest_path", lambda: manifest)
    assert native.stale_reason() == "no build record"
    digests = {module: native.source_digest(module) for module in native.COMPILED_MODULES}
    monkeypatch.setattr(native, "built_extensions", lambda modules=(): list(modules))
    manifest.write_text(json.dumps({"modules": digests}), encoding="utf-8")
    assert native.stale_reason() is None
    changed = native.COMPILED_MODULES[3]
    manifest.write_text(json.dumps({"modules": {**digests, changed: "0" * 64}}),
                        encoding="utf-8")
    assert native.stale_reason() == f"{changed} changed since it was compiled"


def test_a_module_dropped_from_the_list_makes_the_build_stale(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A build that compiled a module the list no longer names (a checkout that dropped it)
    left its extension module beside the source, which Python would import first."""
    manifest = tmp_path / native.MANIFEST_NAME
    monkeypatch.setattr(native, "manifest_path", lambda: manifest)
    monkeypatch.setattr(native, "built_extensions", lambda modules=(): list(modules))
    digests = {module: native.source_digest(module) for module in native.COMPILED_MODULES}
    generated = "plant_emulator.generated_periods"
    dropped = "pneusus_hil.can.codec"  # not one of the compiled modules
    manifest.write_text(json.dumps({"modules": {**digests, generated: "0" * 64},
                                    "generated": [generated]}), encoding="utf-8")
    assert native.stray_modules() == [] and native.stale_reason() is None
    manifest.write_text(json.dumps({"modules": {**digests, dropped: "1" * 64, generated: "0" * 64},
                                    "generated": [generated]}), encoding="utf-8")
    assert native.stray_modules() == [dropped]
    assert native.stale_reason() == (
        f"{dropped} was compiled but is no longer one of the compiled modules")
    # Gone from disk (the build removes what its record names): nothing stray is left.
    monkeypatch.setattr(native, "built_extensions", lambda modules=(): [
        module for module in modules if module != dropped])
    assert native.stray_modules() == [] and native.stale_reason() is None


def test_every_compiled_module_exists_and_builds_are_not_committed() -> None:
    for module in native.COMPILED_MODULES:
        assert native.source_path(module).is_file(), module
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8")
    for pattern in ("*.cpython-*.so", "*__mypyc.*", "pneusus_hil/native-build.json"):
        assert pattern in ignored.splitlines(), pattern


def test_a_law_of_ones_own_may_subclass_the_compiled_base() -> None:
    """GuardedStep and FullStateMeasurement stay open to interpreted subclasses (a user's law,
    a test's recording path), compiled or not."""
    from pneusus_hil.control.base import ControlOutput, GuardedStep, Measurement
    from pneusus_hil.sim.closed_loop import FullStateMeasurement

    class HoldOneVolt(GuardedStep):
        name = "hold-one-volt"
        signal_names = ("held_v",)

        def reset(self, *arguments: object) -> None:
            self.steps = 0

        def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
            self.steps += 1
            return ControlOutput(1.0, {"held_v": 1.0})

    class Counting(FullStateMeasurement):
        count = 0

        def measure(self, t_s, state, plant):  # type: ignore[no-untyped-def]
            Counting.count += 1
            return super().measure(t_s, state, plant)

    law = HoldOneVolt()
    result = run_closed_loop(paper_scenario(), law, 500.0, Counting(), 0.1)
    assert law.steps == Counting.count == 51  # rows 0 .. 50 (0.1 s at 500 Hz)
    assert result.series["valve_voltage_v"].tolist() == [1.0] * 51


def test_every_road_and_load_profile_pickles_as_itself() -> None:
    """Native when compiled, the profiles pickle as their fields (PickledByFields); the ISO
    road rebuilds its table from its own."""
    import pickle

    from plant_emulator.profiles import ConstantMass, SineMass, StepMass
    from plant_emulator.road import BumpRoad, FlatRoad, Iso8608Road, SineRoad, StepRoad

    roads = [SineRoad(0.03, 2.0), FlatRoad(), BumpRoad(0.05, 2.0, 10.0, 0.5),
             StepRoad(0.04, 0.5, 8.0, 0.2, 3.0), StepRoad(-0.04, 0.5, 8.0, 0.2),
             Iso8608Road("B", 15.0, 2.0, 3)]
    for road in roads:
        copy = pickle.loads(pickle.dumps(road))
        assert copy == road and type(copy) is type(road)
        for t_s in (0.0, 0.31, 0.77, 1.93):
            assert (copy.height_m(t_s), copy.velocity_m_s(t_s)) == (
                road.height_m(t_s), road.velocity_m_s(t_s))
    for load in (ConstantMass(500.0), SineMass(550.0, 80.0, 2.0), StepMass(550.0, 700.0, 0.4)):
        copy = pickle.loads(pickle.dumps(load))
        assert copy == load and [copy.mass_kg(t) for t in (0.0, 0.5)] == [
            load.mass_kg(t) for t in (0.0, 0.5)]
    assert SineRoad(1, 2).height_m(0.1) == SineRoad(1.0, 2.0).height_m(0.1)  # ints are numbers


def test_the_nominal_model_and_skyhook_settings_pickle_and_stay_frozen() -> None:
    """Native when compiled (read every period), both pickle as their fields, compare and hash
    as data, and refuse assignment as the frozen data classes they are."""
    import dataclasses
    import pickle

    from pneusus_hil.control.parameters import ControllerParameters, NominalModel
    from pneusus_hil.control.skyhook import SkyhookSettings

    model = dataclasses.replace(NominalModel(), sprung_mass_kg=612.5,
                                bellow_pressure_floor_pa=-2e5)
    settings = SkyhookSettings(damper_share=0.25, pressure_gain_1_s=90.0)
    for value in (model, settings, ControllerParameters(nominal=model)):
        copy = pickle.loads(pickle.dumps(value))
        assert copy == value and type(copy) is type(value) and hash(copy) == hash(value)
    assert model.g3(0.01, -0.02) == pickle.loads(pickle.dumps(model)).g3(0.01, -0.02)
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.sprung_mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.damper_share = 1.0  # type: ignore[misc]
