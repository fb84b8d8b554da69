"""Sweeps on Dask distributed: a LocalCluster, a killed and restarted sweep, a scheduler and
two workers started as separate processes. Everything listens on 127.0.0.1."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from pneusus_hil.sweep.engine import DaskExecutor, execute, local_worker_environment
from pneusus_hil.sweep.identity import code_version
from pneusus_hil.sweep.run import RunSpec, run_one
from pneusus_hil.sweep.spec import load_sweep, plan_sweep
from pneusus_hil.sweep.store import MemoryStore
from pneusus_hil.sweep.table import read_table
from tests.cli.conftest import run_in_process
from tests.sweep.conftest import GRID_20, same_number, same_rows, write_spec

pytestmark = pytest.mark.slow

KPI = "rms_acceleration_iso_wk_m_s2"
DASK = str(Path(sys.executable).with_name("dask"))
VOLATILE = ("wall_time_s", "host")
"""Columns that say where and how fast a run ran, not what it computed."""


def _worker_pids(rows: list[dict]) -> set[int]:
    return {int(row["host"].rsplit(":", 1)[1]) for row in rows}


def test_a_local_cluster_sweep_equals_the_same_runs_done_serially(
    grid_20: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cluster"
    result = run_in_process(capsys, "sweep", str(grid_20), "--workers", "2", "--out", str(out),
                            "--batch-s", "0.3")
    assert result.returncode == 0, result.stderr
    assert "Dask LocalCluster, 2 worker processes on 127.0.0.1" in result.stderr
    assert re.search(r"dashboard: http://127\.0\.0\.1:\d+/status", result.stderr)
    rows = read_table(out / "sweep.parquet")
    assert len(rows) == 20
    pids = _worker_pids(rows)
    assert len(pids) == 2 and os.getpid() not in pids  # both workers ran, not this process
    runs = plan_sweep(load_sweep(grid_20), code_version())
    kpi_names = [name for name in rows[0] if name.startswith(("rms_", "max_", "peak_", "ppf_",
                                                               "settling", "total_", "saturated",
                                                               "divergence_time", "duration_s"))]
    assert KPI in kpi_names and len(kpi_names) >= 14
    for run, row in zip(runs, rows, strict=True):
        serial = run_one(run.spec)  # in this process, one after the other
        assert row["run"] == run.run_label and row["status"] == serial.status == "ok"
        for name in kpi_names:
            assert same_number(row[name], serial.kpis[name]), (run.run_label, name)


@pytest.fixture
def killable(tmp_path: Path) -> Iterator[list[subprocess.Popen]]:
    """Processes a test starts in their own session; whatever is left is killed by group."""
    started: list[subprocess.Popen] = []
    yield started
    for process in started:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=30)


def _stored(out: Path) -> dict[Path, tuple[int, int]]:
    return {path: (path.stat().st_ino, path.stat().st_mtime_ns)
            for path in (out / "runs").glob("*/*.json")}


def test_a_killed_sweep_started_again_recomputes_nothing_it_has(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], killable: list[subprocess.Popen]
) -> None:
    spec = write_spec(tmp_path, GRID_20.replace("count = 5", "count = 10"))  # 40 runs
    total, out = 40, tmp_path / "out"
    log = (tmp_path / "killed.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.cli", "sweep", str(spec), "--workers", "2",
         "--out", str(out), "--batch-s", "0.3"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    killable.append(process)
    deadline = time.monotonic() + 180.0
    while len(_stored(out)) < total // 2 if out.exists() else True:
        assert process.poll() is None, (tmp_path / "killed.log").read_text()
        assert time.monotonic() < deadline, "the sweep did not store half its runs in time"
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)  # the client, its scheduler and its workers
    process.wait(timeout=30)
    before = _stored(out)
    assert total // 2 <= len(before) < total
    assert not (out / "sweep.parquet").exists()  # it died before the end

    again = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out))
    assert again.returncode == 0, again.stderr
    computed, reused = map(int, re.match(r"(\d+) computed, (\d+) reused",
                                         again.stdout.splitlines()[-1]).groups())
    assert (computed, reused) == (total - len(before), len(before))
    after = _stored(out)
    assert len(after) == total
    assert all(after[path] == identity for path, identity in before.items())  # not rewritten

    reference = tmp_path / "reference"
    assert run_in_process(capsys, "sweep", str(spec), "--workers", "1",
                          "--out", str(reference)).returncode == 0
    resumed_rows = read_table(out / "sweep.parquet")
    assert same_rows(resumed_rows, read_table(reference / "sweep.parquet"), ignore=VOLATILE)
    assert {row["status"] for row in resumed_rows} == {"ok"}


def _start(command: list[str], log: Path, killable: list[subprocess.Popen]) -> subprocess.Popen:
    process = subprocess.Popen(command, stdout=log.open("w"), stderr=subprocess.STDOUT,
                               start_new_session=True)
    killable.append(process)
    return process


def test_a_sweep_runs_on_a_scheduler_and_two_workers_started_apart(
    grid_20: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    killable: list[subprocess.Popen],
) -> None:
    scheduler_file = tmp_path / "scheduler.json"
    scheduler = _start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                        "--dashboard-address", "127.0.0.1:0", "--idle-timeout", "300",
                        "--scheduler-file", str(scheduler_file)],
                       tmp_path / "scheduler.log", killable)
    deadline = time.monotonic() + 60.0
    while not scheduler_file.exists() or not scheduler_file.read_text().strip():
        assert scheduler.poll() is None, (tmp_path / "scheduler.log").read_text()
        assert time.monotonic() < deadline, "the scheduler did not start"
        time.sleep(0.1)
    time.sleep(0.2)
    address = json.loads(scheduler_file.read_text())["address"]
    assert address.startswith("tcp://127.0.0.1:")
    workers = [
        _start([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                "--no-nanny", "--no-dashboard", "--death-timeout", "60", "--name", f"w{i}",
                "--local-directory", str(tmp_path / f"w{i}")],
               tmp_path / f"worker-{i}.log", killable)
        for i in range(2)
    ]
    from distributed import Client

    with Client(address, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)

    out = tmp_path / "out"
    result = run_in_process(capsys, "sweep", str(grid_20), "--scheduler", address,
                            "--out", str(out), "--batch-s", "0.3")
    assert result.returncode == 0, result.stderr
    assert f"on Dask scheduler {address}" in result.stderr
    assert "dashboard: http://127.0.0.1:" in result.stderr
    rows = read_table(out / "sweep.parquet")
    assert len(rows) == 20 and {row["status"] for row in rows} == {"ok"}
    assert _worker_pids(rows) == {worker.pid for worker in workers}

    # a run that raises on a worker is one error row; the rest of the batch goes on
    good = plan_sweep(load_sweep(grid_20), code_version())[1].spec
    broken = RunSpec(key="e" * 64, scenario=good.scenario, controller="no-such-controller",
                     rate_hz=200.0)
    executor = DaskExecutor(address=address)
    try:
        outcomes = list(executor.run([[broken, good]], code_version()))  # one task
        report = execute([broken, good], MemoryStore(), executor, code_version())
    finally:
        executor.close()
    [(index, records)] = outcomes
    assert index == 0 and [record.status for record in records] == ["error", "ok"]
    again = report.records[good.key].kpis
    assert all(same_number(value, again[name]) for name, value in records[1].kpis.items())
    failed = report.records[broken.key]
    assert failed.status == "error"
    assert failed.error.startswith("ConfigError: controller = 'no-such-controller'")
    assert int(failed.host.rsplit(":", 1)[1]) in {worker.pid for worker in workers}


def test_the_local_cluster_listens_on_loopback_only() -> None:
    # The nannies run in this process and copy their environment into its os.environ.
    inherited = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    executor = DaskExecutor(workers=1)
    try:
        info = executor._client.scheduler_info()
        addresses = [info["address"], *info["workers"],
                     *(worker["nanny"] for worker in info["workers"].values())]
        assert executor.dashboard_link is not None
        addresses.append(executor.dashboard_link)
        environments = executor._client.run(lambda: {
            name: os.environ.get(name) for name in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")})
    finally:
        executor.close()
    assert len(addresses) == 4
    assert all(re.match(r"(tcp|http)://127\.0\.0\.1:\d+", address) for address in addresses)
    # The workers keep Dask's one-thread BLAS setting but not its malloc trim threshold.
    assert list(environments.values()) == [
        {"MALLOC_TRIM_THRESHOLD_": inherited, "OMP_NUM_THREADS": "1"}]


def test_the_local_worker_environment_drops_only_the_malloc_trim_threshold() -> None:
    dask_default = {"MALLOC_TRIM_THRESHOLD_": 65536, "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1}
    assert local_worker_environment(dask_default) == {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1}
    assert local_worker_environment({}) == {}
    assert dask_default["MALLOC_TRIM_THRESHOLD_"] == 65536  # the configured mapping is untouched
