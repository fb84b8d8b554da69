"""``pneusus-hil sweep SPEC.toml``: a scenario campaign (grid or Monte Carlo) on Dask.

Plans every run of the spec (:mod:`pneusus_hil.sweep.spec`) and validates each resolved
scenario before anything runs (a bad spec is one line and exit code 2), then executes the runs
that ``--out``/runs does not hold yet on a ``LocalCluster`` of this machine's cores (scheduler,
workers and dashboard on 127.0.0.1), on ``--scheduler tcp://host:8786``, or in this process
for tiny sweeps and ``--workers 1``. Every result is stored as it arrives, so the same command
after an interruption recomputes nothing it has. Writes ``sweep.parquet``, ``sweep.csv``,
``summary.md`` and figures to ``--out``; progress goes to stderr.

Exit codes: 0 when every run has a result (failed runs are rows too), 1 when some did not get
one (tasks lost, or ``--max-runs`` reached: run the same command again), 2 for a bad spec or
option, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.comparison import print_stderr

MAXIMUM_WORKERS = 256
PROGRESS_INTERVAL_S = 1.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` parser."""
    parser = subparsers.add_parser(
        "sweep",
        help="run a scenario sweep (grid or Monte Carlo) on Dask, resumable",
        description="Run every grid point x Monte Carlo sample x rate x controller of SPEC "
        "(see scenarios/sweep-example.toml) on a local Dask cluster or a scheduler; results "
        "are stored per run under --out/runs and reused when the command runs again.",
    )
    parser.add_argument("spec", help="the sweep TOML file")
    parser.add_argument(
        "--scheduler", default=None,
        help="address of a running Dask scheduler, tcp://host:8786 (default: a LocalCluster "
        "on this machine, 127.0.0.1 only)",
    )
    parser.add_argument(
        "--workers", default=None,
        help="worker processes of the local cluster (default: every core; 1 runs in this "
        "process); not with --scheduler",
    )
    parser.add_argument("--out", default=None, help="output directory (default: out/sweep-NAME)")
    parser.add_argument(
        "--batch-s", default=None,
        help="estimated work per Dask task in s; the per-task overhead stays near 1 %% "
        "(default: 1.0)",
    )
    parser.add_argument(
        "--max-runs", default=None,
        help="compute at most about this many runs now, then stop; the next call continues "
        "(default: every run)",
    )
    parser.add_argument(
        "--retry-errors", action="store_true",
        help="run again the stored runs that raised (their error rows are kept otherwise)",
    )
    parser.add_argument(
        "--sensor-path", action="store_true",
        help="run every controller but passive through the daemon's measurement path (as the "
        "spec's sensor_path = true; the runs are stored apart from full-state ones)",
    )
    parser.add_argument(
        "--dry-run", action="store_true",
        help="plan and validate every run, print the counts, run nothing",
    )
    parser.set_defaults(func=run)


def _integer(option: str, text: str | None, low: int, high: int) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(option, text, "must be an integer") from None
    if not low <= value <= high:
        raise ConfigError(option, text, f"allowed: {low} to {high}")
    return value


def _seconds(option: str, text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(option, text, "must be a number") from None
    if not 0.01 <= value <= 3600.0:
        raise ConfigError(option, text, "allowed: 0.01 to 3600 s")
    return value


def _scheduler(text: str | None) -> str | None:
    if text is None:
        return None
    address = text.strip()
    host_port = address.split("://", 1)[-1]
    if not address or ":" not in host_port or not host_port.rsplit(":", 1)[-1].isdigit():
        raise ConfigError("--scheduler", text, "a scheduler address like tcp://host:8786")
    return address


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM ends the sweep like Ctrl-C does (the cluster is closed, results kept)."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(arguments: argparse.Namespace) -> int:
    """Plan, validate, execute and report the sweep; returns the exit code."""
    from pneusus_hil.sweep.engine import (
        DEFAULT_BATCH_TARGET_S,
        Executor,
        ProgressState,
        choose_executor,
        execute,
        format_duration,
        format_progress,
        status_counts,
    )
    from pneusus_hil.sweep.identity import code_version, code_version_text
    from pneusus_hil.sweep.run import RunSpec
    from pneusus_hil.sweep.spec import load_sweep, plan_sweep, run_count
    from pneusus_hil.sweep.store import DirectoryStore
    from pneusus_hil.sweep.summary import facts_line, write_summary
    from pneusus_hil.sweep.table import sweep_rows, write_table

    started = time.perf_counter()
    scheduler = _scheduler(arguments.scheduler)
    workers = _integer("--workers", arguments.workers, 1, MAXIMUM_WORKERS)
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers", arguments.workers,
                          "not with --scheduler (the cluster has its own workers)")
    batch_s = _seconds("--batch-s", arguments.batch_s) or DEFAULT_BATCH_TARGET_S
    max_runs = _integer("--max-runs", arguments.max_runs, 1, 10**9)
    spec = load_sweep(arguments.spec)
    if arguments.sensor_path:
        spec = dataclasses.replace(spec, sensor_path=True)
    version = code_version()
    runs = plan_sweep(spec, version)
    points = len({run.point for run in runs})
    samples = spec.monte_carlo.samples if spec.monte_carlo else 1
    unique = len({run.spec.key for run in runs})
    shape = (f"{points} grid point(s) x {samples} sample(s) x {len(spec.rates_hz)} rate(s) x "
             f"{len(spec.controllers)} controllers = {run_count(spec)} runs")
    if unique != len(runs):
        shape += f" ({unique} distinct)"
    if spec.sensor_path:
        shape += ", every controller but passive through the daemon's measurement path"
    if arguments.dry_run:
        print(f"sweep {spec.name}: {shape}; every scenario is valid")
        print(f"code: {code_version_text(version)}")
        return 0
    out_dir = Path(arguments.out or f"out/sweep-{spec.name}")
    out_dir.mkdir(parents=True, exist_ok=True)
    store = DirectoryStore(out_dir / "runs")
    print_stderr(f"sweep {spec.name}: {shape}")
    print_stderr(f"code: {code_version_text(version)}")

    base_factory = choose_executor(scheduler, workers)

    def factory(pending: Sequence[RunSpec]) -> Executor:
        executor = base_factory(pending)
        print_stderr(f"running {len(pending)} runs on {executor.description}")
        if executor.dashboard_link:
            note = "" if _has_bokeh() else " (install bokeh for its plots)"
            print_stderr(f"dashboard: {executor.dashboard_link}{note}")
        return executor

    last_line = [0.0]

    def progress(state: ProgressState) -> None:
        now = time.perf_counter()
        if state.done == state.total or now - last_line[0] >= PROGRESS_INTERVAL_S:
            last_line[0] = now
            print_stderr(format_progress(state, f"sweep {spec.name}"))

    try:
        with _sigterm_interrupts():
            report = execute(
                [run.spec for run in runs], store, factory, version,
                batch_target_s=batch_s, retry_errors=arguments.retry_errors,
                max_computed=max_runs, on_progress=progress,
            )
    except KeyboardInterrupt:
        print_stderr(f"sweep {spec.name} interrupted: every finished run is stored in "
                     f"{store.directory}/; the same command continues where it stopped")
        raise
    rows = sweep_rows(runs, report.records)
    keys = {run.spec.key for run in runs}
    counts = status_counts({key: report.records[key] for key in keys if key in report.records})
    missing = unique - sum(1 for key in keys if key in report.records)
    if missing:
        counts["pending"] = missing
    wall_time_s = time.perf_counter() - started
    metadata = {
        "sweep": spec.name,
        "spec": str(arguments.spec),
        "code_version": code_version_text(version),
        "runs": str(len(rows)),
    }
    parquet_path, csv_path = write_table(rows, out_dir, metadata=metadata)
    batches = report.batch_sizes
    facts = [
        f"spec `{arguments.spec}`: {shape}",
        f"this invocation: {report.computed} runs computed, {report.reused} reused from "
        f"`{store.directory}/`, {report.lost} lost; {report.tasks} tasks"
        + (f" of {min(batches)}-{max(batches)} runs" if batches else "")
        + f" on {report.executor}; wall time {format_duration(wall_time_s)}",
        f"status of the distinct runs: {facts_line(counts)}",
        f"code: {code_version_text(version)}",
    ]
    summary_path, figures = write_summary(rows, out_dir, f"Sweep {spec.name}", facts)
    print((out_dir / "summary.md").read_text())
    written = [parquet_path, csv_path, summary_path, *figures]
    print(f"wrote {len(written)} files to {out_dir}/: " + ", ".join(p.name for p in written))
    print(f"{report.computed} computed, {report.reused} reused, {report.lost} lost; "
          f"wall time {wall_time_s:.1f} s")
    if report.lost or missing:
        print_stderr(f"sweep {spec.name}: {report.lost + missing} runs have no result yet; run "
                     "the same command again to finish")
        return 1
    return 0


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True
