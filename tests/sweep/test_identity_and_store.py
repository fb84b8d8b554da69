"""Content keys (resolved scenario + controller + rate + code version) and the per-run store."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from pathlib import Path

import pytest

from pneusus_hil.sim.scenario import scenario_from_mapping
from pneusus_hil.sweep import identity
from pneusus_hil.sweep.identity import (
    RESULT_SOURCES,
    code_version,
    flatten_scenario,
    run_key,
    source_hash,
)
from pneusus_hil.sweep.run import RunRecord, RunSpec, run_one
from pneusus_hil.sweep.store import STRAY_AGE_S, DirectoryStore, MemoryStore

REPOSITORY = Path(__file__).resolve().parents[2]


def _resolved(table: dict) -> dict:
    return flatten_scenario(scenario_from_mapping(table, None, "x"))


def test_the_resolved_scenario_has_every_field_by_its_schema_path() -> None:
    resolved = _resolved({"base": "iso8608-c", "duration_s": 2.0,
                          "road": {"kind": "iso8608", "road_class": "B", "seed": 4},
                          "faults": [{"kind": "drop", "start_s": 0.5, "end_s": 1.0}]})
    assert resolved["duration_s"] == 2.0
    assert resolved["road.kind"] == "iso8608" and resolved["road.seed"] == 4
    assert resolved["road.duration_s"] == 2.0
    assert resolved["plant.valve_flow_gain_kg_s_v"] == 0.0015
    assert resolved["mass.kind"] == "constant"
    assert resolved["initial_state.bellow_pressure_pa"] == 0.5e5
    assert resolved["controller.performance.rho_inf_m"] == 0.0029
    assert resolved["controller.skyhook.damper_share"] == 0.5
    assert json.loads(resolved["faults"])[0]["kind"] == "drop"
    assert all(not name.startswith("road._") for name in resolved)
    assert all(isinstance(value, str | int | float | bool) for value in resolved.values())


def test_the_key_follows_every_input_and_only_the_inputs() -> None:
    version = code_version()
    paper = _resolved({"base": "paper"})
    key = run_key(paper, "lqr", 500.0, version)
    assert key == run_key(_resolved({"base": "paper", "name": "other label"}), "lqr", 500.0,
                          version)
    # a default written out is the same run
    assert key == run_key(_resolved({"base": "paper", "plant": {"valve_flow_gain_kg_s_v":
                                                                0.0015}}), "lqr", 500.0, version)
    changed = [
        run_key(_resolved({"base": "paper", "plant": {"valve_flow_gain_kg_s_v": 0.0016}}),
                "lqr", 500.0, version),
        run_key(_resolved({"base": "paper", "controller": {"lqr": {"voltage_scale_v": 9.0}}}),
                "lqr", 500.0, version),
        run_key(paper, "skyhook", 500.0, version),
        run_key(paper, "lqr", 200.0, version),
        run_key(paper, "lqr", 500.0, {**version, "sources": "0" * 64}),
        run_key(paper, "lqr", 500.0, {**version, "numpy": "0.0"}),
    ]
    assert len({key, *changed}) == len(changed) + 1


def test_the_source_hash_covers_the_result_sources_and_nothing_else(tmp_path: Path) -> None:
    for entry in RESULT_SOURCES:
        source = REPOSITORY / entry
        target = tmp_path / entry
        if source.is_dir():
            shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, target)
    original = source_hash(tmp_path)
    assert original == source_hash(REPOSITORY) == code_version()["sources"]
    (tmp_path / "pneusus_hil" / "cli").mkdir(parents=True)
    (tmp_path / "pneusus_hil" / "cli" / "x.py").write_text("# presentation only\n")
    assert source_hash(tmp_path) == original
    model = tmp_path / "plant_emulator" / "model.py"
    model.write_text(model.read_text() + "\n# a change\n")
    assert source_hash(tmp_path) != original
    model.unlink()
    with pytest.raises(FileNotFoundError):
        (tmp_path / "pneusus_hil" / "config.py").unlink()
        source_hash(tmp_path)


def test_code_version_is_the_package_sources_and_libraries() -> None:
    version = code_version()
    assert set(version) == {"package", "sources", "numpy", "scipy", "control"}
    assert version["package"] == "0.1.0" and len(version["sources"]) == 64
    assert "sources " + version["sources"][:12] in identity.code_version_text(version)


def _spec(key: str = "ab" * 32) -> RunSpec:
    return RunSpec(key=key, scenario={"base": "bump", "duration_s": 0.3}, controller="skyhook",
                   rate_hz=200.0)


def test_a_stored_run_reads_back_equal_with_nan_and_none(tmp_path: Path) -> None:
    store = DirectoryStore(tmp_path / "runs")
    record = run_one(_spec())
    assert record.status == "ok"
    assert math.isnan(record.kpis["divergence_time_s"])
    store.put(record, _spec(), code_version())
    path = store.path(record.key)
    assert path.parent.name == record.key[:2] and path.name == f"{record.key}.json"
    again = DirectoryStore(tmp_path / "runs").get(record.key)
    assert again is not None
    assert dataclasses.asdict(again).keys() == dataclasses.asdict(record).keys()
    for name, value in record.kpis.items():
        assert value == again.kpis[name] or (math.isnan(value) and math.isnan(again.kpis[name]))
    assert again.divergence_time_s is None and again.wall_time_s == record.wall_time_s
    document = json.loads(path.read_text())
    assert document["spec"]["controller"] == "skyhook"
    assert document["code_version"] == code_version()
    assert not list(path.parent.glob(".*.tmp"))


def test_lost_and_pending_runs_are_never_stored(tmp_path: Path) -> None:
    store, memory = DirectoryStore(tmp_path), MemoryStore()
    for status in ("lost", "pending"):
        record = RunRecord(key=status * 16, status=status, error="task lost")
        store.put(record, _spec(record.key), {})
        memory.put(record, _spec(record.key), {})
        assert store.get(record.key) is None and memory.get(record.key) is None


def test_a_damaged_file_counts_as_absent_and_old_stray_temporaries_go(tmp_path: Path) -> None:
    store = DirectoryStore(tmp_path)
    key = "cd" * 32
    store.path(key).parent.mkdir(parents=True)
    store.path(key).write_text('{"record": {"key": "cd')
    assert store.get(key) is None and store.unreadable == [store.path(key)]
    old = store.path(key).parent / f".{key}.json.abc.tmp"
    young = store.path(key).parent / f".{key}.json.def.tmp"
    old.write_text("partial")
    young.write_text("partial")
    past = time.time() - STRAY_AGE_S - 10.0
    os.utime(old, (past, past))
    DirectoryStore(tmp_path)
    assert not old.exists() and young.exists()
