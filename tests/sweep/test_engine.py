"""The engine in this process: batching, failing runs as rows, stopping and resuming."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pneusus_hil.suite.definition import bump_case
from pneusus_hil.suite.runner import SuiteJob, run_job, run_jobs
from pneusus_hil.sweep import run as run_module
from pneusus_hil.sweep.engine import (
    ProgressState,
    SerialExecutor,
    execute,
    format_progress,
    make_batches,
)
from pneusus_hil.sweep.identity import code_version
from pneusus_hil.sweep.run import CodeVersionMismatchError, RunSpec, run_batch
from pneusus_hil.sweep.spec import load_sweep, plan_sweep
from pneusus_hil.sweep.store import DirectoryStore, MemoryStore
from tests.sweep.conftest import BASE_SCENARIO, write_spec

SMALL = """
name = "small"
controllers = ["skyhook", "cfc"]
rates_hz = [200.0]
""" + BASE_SCENARIO.format(duration=0.3) + """
[grid]
"road.amplitude_m" = [0.02, 0.04, 0.06]
"""


def _specs(count: int, estimated_s: float = 0.1) -> list[RunSpec]:
    return [RunSpec(key=f"{index:064x}", scenario={}, controller="passive", rate_hz=200.0,
                    estimated_s=estimated_s) for index in range(count)]


def test_batches_hold_about_the_target_and_feed_every_worker_several() -> None:
    batches = make_batches(_specs(200), workers=2, target_s=1.0)
    assert [len(batch) for batch in batches] == [10] * 20
    assert [spec.key for batch in batches for spec in batch] == [s.key for s in _specs(200)]
    few = make_batches(_specs(16), workers=2, target_s=1.0)
    assert len(few) >= 8  # at least 4 tasks per worker when there are enough runs
    assert make_batches(_specs(3, estimated_s=5.0), workers=2) == [[s] for s in
                                                                   _specs(3, estimated_s=5.0)]
    assert make_batches([], workers=2) == []


def _planned(tmp_path: Path) -> list:
    return plan_sweep(load_sweep(write_spec(tmp_path, SMALL)), code_version())


def test_a_run_that_raises_is_an_error_row_and_the_others_go_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = _planned(tmp_path)
    original = run_module.run_closed_loop

    def flaky(scenario, controller, rate_hz, *args, **kwargs):
        if controller.name == "cfc" and scenario.road.amplitude_m == 0.04:
            raise FloatingPointError("overflow in the valve model")
        return original(scenario, controller, rate_hz, *args, **kwargs)

    monkeypatch.setattr(run_module, "run_closed_loop", flaky)
    store = DirectoryStore(tmp_path / "runs")
    report = execute([r.spec for r in runs], store, SerialExecutor(), code_version())
    statuses = [report.records[r.spec.key].status for r in runs]
    assert statuses.count("error") == 1 and statuses.count("ok") == len(runs) - 1
    failed = next(report.records[r.spec.key] for r in runs
                  if report.records[r.spec.key].status == "error")
    assert failed.error == "FloatingPointError: overflow in the valve model"
    assert failed.kpis == {} and "FloatingPointError" in failed.detail
    # the error row is stored: started again, nothing runs (not even the failed one) ...
    monkeypatch.setattr(run_module, "run_closed_loop", None)
    again = execute([r.spec for r in runs], store, SerialExecutor(), code_version())
    assert (again.computed, again.reused) == (0, len(runs))
    # ... unless asked to retry errors
    monkeypatch.setattr(run_module, "run_closed_loop", original)
    retried = execute([r.spec for r in runs], store, SerialExecutor(), code_version(),
                      retry_errors=True)
    assert (retried.computed, retried.reused) == (1, len(runs) - 1)
    assert retried.records[failed.key].status == "ok"


def test_a_stopped_sweep_resumes_without_recomputing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = _planned(tmp_path)
    specs = [r.spec for r in runs]
    store = DirectoryStore(tmp_path / "runs")
    first = execute(specs, store, SerialExecutor(), code_version(), batch_target_s=0.01,
                    max_computed=4)
    assert first.stopped_early and first.computed == 4
    computed: list[str] = []
    original = run_module.run_one

    def counting(spec):
        computed.append(spec.key)
        return original(spec)

    monkeypatch.setattr(run_module, "run_one", counting)
    states: list[ProgressState] = []
    second = execute(specs, store, SerialExecutor(), code_version(), on_progress=states.append)
    assert (second.reused, second.computed) == (4, len(specs) - 4)
    assert len(computed) == len(specs) - 4
    assert not set(computed) & {key for key in first.records}
    assert states[0].reused == 4 and states[-1].done == len(specs)


def test_a_worker_with_other_code_is_refused() -> None:
    with pytest.raises(CodeVersionMismatchError, match="runs pneusus-hil"):
        run_batch(_specs(1), {**code_version(), "sources": "f" * 64})


def test_progress_line_has_counts_rate_and_eta() -> None:
    state = ProgressState(total=200, reused=12, computed=28, failed=2, elapsed_s=10.0)
    assert format_progress(state, "sweep x") == (
        "sweep x: 40/200 runs (12 stored before), 2 failed, 2.8 runs/s, ETA 57 s")
    assert format_progress(ProgressState(total=5, reused=5)).endswith("- runs/s, ETA 0 s")


def test_the_suite_runs_through_the_engine_and_its_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    case = bump_case(0.02, 2.0, 10.0, start_time_s=0.05, duration_s=0.3)
    jobs = [SuiteJob(case, name, 200.0) for name in ("passive", "skyhook")]
    store = DirectoryStore(tmp_path / "runs")
    first = run_jobs(jobs, workers=1, store=store)
    assert [r.controller for r in first] == ["passive", "skyhook"]
    assert first[1].kpis == run_job(jobs[1]).kpis
    monkeypatch.setattr(run_module, "run_closed_loop", None)  # anything recomputed would fail
    again = run_jobs(jobs, workers=2, store=store)
    assert [r.kpis for r in again] == [r.kpis for r in first]
    broken = run_jobs([SuiteJob(case, "lqr", 200.0)], store=MemoryStore())
    assert broken[0].error.startswith("TypeError") and math.isnan(
        broken[0].kpis["rms_acceleration_iso_wk_m_s2"])
