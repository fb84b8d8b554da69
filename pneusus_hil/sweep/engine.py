"""The sweep engine: run what is not stored yet, in batches, in process or on Dask distributed.

:func:`execute` is the one code path of sweeps and of the road suite:

1. every planned :class:`~pneusus_hil.sweep.run.RunSpec` whose key the store already holds is
   reused (errors too, unless ``retry_errors``); identical keys run once;
2. the rest is cut into batches (:func:`make_batches`) of about ``batch_target_s`` of
   estimated work each, but small enough that every worker gets several, so the scheduling
   overhead (a few ms per task here, see ``benchmarks/sweep_speedup.py``) stays around 1 % and
   the last tasks do not leave workers idle for long;
3. an :class:`Executor` runs the batches (:class:`SerialExecutor` in this process,
   :class:`DaskExecutor` on a ``LocalCluster`` of worker processes or on a running scheduler);
   each record is stored the moment its batch comes back, so an interruption loses at most
   the batches in flight;
4. a batch that is lost (worker killed, cluster gone) gives ``lost`` records, which are not
   stored and run again next time; a worker with other code than the planner's
   (:class:`~pneusus_hil.sweep.run.CodeVersionMismatchError`) stops the sweep with one line.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from pneusus_hil import native
from pneusus_hil.errors import PneususError
from pneusus_hil.sweep.run import (
    STATUS_DIVERGED,
    STATUS_ERROR,
    STATUS_LOST,
    CodeVersionMismatchError,
    RunRecord,
    RunSpec,
    run_batch,
)
from pneusus_hil.sweep.store import ResultStore

DEFAULT_BATCH_TARGET_S = 1.0
"""Estimated work per task in s: ~1 % of it is Dask's per-task overhead on this machine."""
TASKS_PER_WORKER = 4
"""At least this many tasks per worker, so the tail of the sweep stays short."""
WORKER_WAIT_S = 60.0
"""How long a sweep on ``--scheduler`` waits for its first worker."""
LOCAL_HOST = "127.0.0.1"

_SECONDS_PER_SIMULATED_S = 0.05
_SECONDS_PER_CONTROL_STEP = 4e-5
_COMPILED_SECONDS_PER_SIMULATED_S = 0.002
_COMPILED_SECONDS_PER_CONTROL_STEP = 1.2e-5


def estimate_run_s(duration_s: float, rate_hz: float) -> float:
    """A rough wall time of one run on this machine (batch sizing and whether to start a
    cluster only). From source: measured 0.03-0.17 s per simulated second over the built-in
    scenarios, controllers and 200-1000 Hz, so the plant's RK4 substeps ~0.05 s per simulated
    second plus ~0.04 ms per control step. Compiled (:mod:`pneusus_hil.native`): 6-18 ms per
    simulated second at 1 kHz (passive to proposed_road), so ~2 ms plus ~0.012 ms a step."""
    if native.status() == "compiled":
        return duration_s * (_COMPILED_SECONDS_PER_SIMULATED_S
                             + _COMPILED_SECONDS_PER_CONTROL_STEP * rate_hz)
    return duration_s * (_SECONDS_PER_SIMULATED_S + _SECONDS_PER_CONTROL_STEP * rate_hz)


def make_batches(
    specs: Sequence[RunSpec], workers: int, target_s: float = DEFAULT_BATCH_TARGET_S
) -> list[list[RunSpec]]:
    """``specs`` in order, cut into batches of about ``target_s`` estimated seconds, and into
    at least ``TASKS_PER_WORKER * workers`` batches when there are that many runs."""
    if not specs:
        return []
    total_s = sum(spec.estimated_s for spec in specs)
    per_task_s = min(target_s, total_s / max(1, TASKS_PER_WORKER * workers))
    batches: list[list[RunSpec]] = [[]]
    load_s = 0.0
    for spec in specs:
        if batches[-1] and load_s + 0.5 * spec.estimated_s > per_task_s:
            batches.append([])
            load_s = 0.0
        batches[-1].append(spec)
        load_s += spec.estimated_s
    return batches


BatchOutcome = tuple[int, list[RunRecord] | BaseException]
"""(batch index, its records, or the exception that lost the batch)."""


class Executor(Protocol):
    """Runs batches and yields them as they finish."""

    description: str
    workers: int
    dashboard_link: str | None

    def run(
        self, batches: Sequence[Sequence[RunSpec]], version: Mapping[str, str]
    ) -> Iterator[BatchOutcome]:
        """Yield every batch's outcome in completion order."""
        ...

    def close(self) -> None:
        """Release workers and connections."""
        ...


class SerialExecutor:
    """Every batch in this process, one after the other (tiny sweeps, ``--jobs 1``)."""

    description = "this process (serial)"
    workers = 1
    dashboard_link: str | None = None

    def run(
        self, batches: Sequence[Sequence[RunSpec]], version: Mapping[str, str]
    ) -> Iterator[BatchOutcome]:
        """Run the batches in order."""
        for index, batch in enumerate(batches):
            yield index, run_batch(batch, version)

    def close(self) -> None:
        """Nothing to release."""


class DaskExecutor:
    """Batches as tasks of Dask distributed.

    Without ``address`` a ``LocalCluster`` of ``workers`` processes with one thread each (the
    loop is pure Python, threads would share one GIL) is started with its scheduler, workers
    and dashboard bound to 127.0.0.1, and without the ``MALLOC_TRIM_THRESHOLD_`` that Dask's
    nannies give their workers by default (:func:`local_worker_environment`); with
    ``address`` (``tcp://host:8786``) the client connects to a running ``dask scheduler`` and
    uses its workers, which must have the same pneusus-hil installed (checked before
    anything is submitted).
    """

    def __init__(self, address: str | None = None, workers: int | None = None,
                 connect_timeout_s: float = 30.0) -> None:
        import dask
        from distributed import Client, LocalCluster

        self._cluster = None
        if address is None:
            count = workers or available_cores()
            environment = local_worker_environment(
                dask.config.get("distributed.nanny.pre-spawn-environ", {}))
            with dask.config.set({"distributed.nanny.pre-spawn-environ": environment}):
                self._cluster = LocalCluster(
                    n_workers=count,
                    threads_per_worker=1,
                    processes=True,
                    host=LOCAL_HOST,
                    scheduler_port=0,
                    dashboard_address=f"{LOCAL_HOST}:0",
                    worker_dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            try:
                self._client = Client(self._cluster, timeout=connect_timeout_s)
            except BaseException:
                self._cluster.close()
                raise
            self.description = f"Dask LocalCluster, {count} worker processes on {LOCAL_HOST}"
        else:
            try:
                self._client = Client(address, timeout=connect_timeout_s)
            except OSError as error:
                raise PneususError(
                    f"--scheduler {address}: cannot connect ({' '.join(str(error).split())})"
                ) from None
            self.description = f"Dask scheduler {address}"
        try:
            self._prepare(address)
        except BaseException:
            self.close()
            raise

    def _prepare(self, address: str | None) -> None:
        from pneusus_hil.sweep.identity import code_version, code_version_text

        if address is not None:
            try:
                self._client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except TimeoutError:
                raise PneususError(
                    f"--scheduler {address}: no worker connected within {WORKER_WAIT_S:g} s "
                    "(start one with: dask worker " + address + ")"
                ) from None
        info = self._client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in info["workers"].values()))
        services = info.get("services", {})
        self.dashboard_link = self._client.dashboard_link if "dashboard" in services else None
        expected = code_version()
        try:
            versions = self._client.run(code_version)
        except Exception as error:
            raise PneususError(
                f"{self.description}: a worker cannot load pneusus-hil "
                f"({type(error).__name__}: {error}); install the same pneusus-hil on every "
                "worker"
            ) from None
        for worker, version in versions.items():
            if dict(version) != dict(expected):
                raise PneususError(
                    f"{self.description}: worker {worker} runs {code_version_text(version)}, "
                    f"this client {code_version_text(expected)}; install the same pneusus-hil "
                    "on every worker"
                )

    def run(
        self, batches: Sequence[Sequence[RunSpec]], version: Mapping[str, str]
    ) -> Iterator[BatchOutcome]:
        """Submit every batch, yield each as it completes."""
        from distributed import as_completed

        futures = {}
        for index, batch in enumerate(batches):
            future = self._client.submit(
                run_batch, list(batch), dict(version),
                key=f"pneusus-sweep-{index}-{batch[0].key[:16]}-{time.time_ns()}",
                pure=False,
            )
            futures[future] = index
        try:
            for future in as_completed(list(futures)):
                index = futures.pop(future)  # released: the worker may forget the result
                try:
                    outcome: list[RunRecord] | BaseException = future.result()
                except CodeVersionMismatchError:
                    raise
                except Exception as error:
                    outcome = error
                del future
                yield index, outcome
        finally:
            if futures:
                self._client.cancel(list(futures))

    def close(self) -> None:
        """Close the client and, for the local default, the cluster."""
        try:
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


def local_worker_environment(environment: Mapping[str, Any]) -> dict[str, Any]:
    """The environment Dask's nannies set for the local cluster's workers: Dask's (one BLAS
    thread) without ``MALLOC_TRIM_THRESHOLD_``. Setting it at all turns off glibc's adaptive
    mmap threshold, so every run's arrays are mapped and faulted in afresh: measured here, 40
    runs of 30 s at 1 kHz took 5.53-5.61 s with Dask's 65536 against 5.35-5.39 s without
    (a worker's runs 5-7 % slower than the same runs in the client). A run frees what it
    allocated, so the memory that trimming would return does not grow."""
    return {name: value for name, value in environment.items()
            if name != "MALLOC_TRIM_THRESHOLD_"}


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class ProgressState:
    """Where a sweep is (for the progress line).

    Attributes:
        total: runs planned (unique keys).
        reused: stored before this invocation.
        computed: finished in this invocation (any status but lost).
        failed: errors, divergences and lost runs so far (reused ones included).
        elapsed_s: since the first batch was handed to the executor.
    """

    total: int
    reused: int = 0
    computed: int = 0
    failed: int = 0
    lost: int = 0
    elapsed_s: float = 0.0

    @property
    def done(self) -> int:
        """Runs with a result (reused + computed + lost)."""
        return self.reused + self.computed + self.lost

    @property
    def rate_per_s(self) -> float:
        """Runs computed per second in this invocation."""
        return self.computed / self.elapsed_s if self.elapsed_s > 0.0 else math.nan

    @property
    def eta_s(self) -> float:
        """Estimated seconds until every run is done."""
        remaining = self.total - self.done
        if remaining == 0:
            return 0.0
        rate = self.rate_per_s
        return remaining / rate if rate > 0.0 else math.nan


def format_progress(state: ProgressState, label: str = "sweep") -> str:
    """``sweep: 40/200 runs (12 stored before), 2 failed, 3.1 runs/s, ETA 52 s``."""
    stored = f" ({state.reused} stored before)" if state.reused else ""
    lost = f", {state.lost} lost" if state.lost else ""
    rate = state.rate_per_s
    rate_text = f"{rate:.1f} runs/s" if math.isfinite(rate) else "- runs/s"
    return (f"{label}: {state.done}/{state.total} runs{stored}, {state.failed} failed{lost}, "
            f"{rate_text}, ETA {format_duration(state.eta_s)}")


def format_duration(seconds: float) -> str:
    """``42 s``, ``3 min 05 s`` or ``?``."""
    if not math.isfinite(seconds):
        return "?"
    if seconds < 60.0:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {rest:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


@dataclass
class ExecutionReport:
    """What :func:`execute` did.

    Attributes:
        records: key -> record of every planned run (``lost`` ones included).
        reused, computed, lost: run counts (unique keys).
        tasks: tasks handed to the executor; batch_sizes: runs per task.
        executor: the executor's description; wall_time_s: the whole call.
        stopped_early: ``max_computed`` was reached before every run had a result.
    """

    records: dict[str, RunRecord] = field(default_factory=dict)
    reused: int = 0
    computed: int = 0
    lost: int = 0
    tasks: int = 0
    batch_sizes: list[int] = field(default_factory=list)
    executor: str = ""
    wall_time_s: float = 0.0
    stopped_early: bool = False


RecordCallback = Callable[[RunRecord, RunSpec, bool], None]
"""Called for every record with (record, its spec, reused?)."""
ProgressCallback = Callable[[ProgressState], None]
ExecutorFactory = Callable[[Sequence[RunSpec]], Executor]
"""Makes the executor once the pending runs are known (None is never called when nothing is
pending, so a fully stored sweep starts no cluster)."""


def _failed(record: RunRecord) -> bool:
    return record.status in (STATUS_ERROR, STATUS_DIVERGED, STATUS_LOST)


def execute(
    specs: Sequence[RunSpec],
    store: ResultStore,
    executor: Executor | ExecutorFactory,
    version: Mapping[str, str],
    *,
    batch_target_s: float = DEFAULT_BATCH_TARGET_S,
    retry_errors: bool = False,
    max_computed: int | None = None,
    on_record: RecordCallback | None = None,
    on_progress: ProgressCallback | None = None,
) -> ExecutionReport:
    """Run every spec that ``store`` does not hold; see the module docstring.

    ``executor`` is an :class:`Executor` or a factory called with the pending specs (and
    closed here when this function made it). With ``max_computed`` the call stops once that
    many runs were computed (at the end of the batch that reaches it; the rest is cancelled
    and left for the next call). Raises :class:`PneususError` when a worker runs
    other code than ``version``; ``KeyboardInterrupt`` passes through after the executor is
    closed (everything finished so far is stored).
    """
    started = time.perf_counter()
    unique: dict[str, RunSpec] = {}
    for spec in specs:
        unique.setdefault(spec.key, spec)
    report = ExecutionReport()
    state = ProgressState(total=len(unique))
    pending: list[RunSpec] = []
    for key, spec in unique.items():
        record = store.get(key)
        if record is None or (retry_errors and record.status == STATUS_ERROR):
            pending.append(spec)
            continue
        report.records[key] = record
        state.reused += 1
        state.failed += _failed(record)
        if on_record is not None:
            on_record(record, spec, True)
    report.reused = state.reused
    if on_progress is not None and (state.reused or not pending):
        on_progress(state)
    if not pending:
        report.executor = "none (every run stored)"
        report.wall_time_s = time.perf_counter() - started
        return report

    owned = not hasattr(executor, "run")
    runner: Executor = executor(pending) if owned else executor  # type: ignore[operator,assignment]
    try:
        report.executor = runner.description
        batches = make_batches(pending, runner.workers, batch_target_s)
        report.tasks = len(batches)
        report.batch_sizes = [len(batch) for batch in batches]
        first_submit = time.perf_counter()
        try:
            for index, outcome in runner.run(batches, version):
                batch = batches[index]
                if isinstance(outcome, BaseException):
                    message = f"task lost: {type(outcome).__name__}: {outcome}"
                    records = [RunRecord(key=spec.key, status=STATUS_LOST, error=message,
                                         controller=spec.controller, rate_hz=spec.rate_hz)
                               for spec in batch]
                else:
                    records = outcome
                for spec, record in zip(batch, records, strict=True):
                    store.put(record, spec, version)
                    report.records[record.key] = record
                    if record.status == STATUS_LOST:
                        state.lost += 1
                    else:
                        state.computed += 1
                    state.failed += _failed(record)
                    if on_record is not None:
                        on_record(record, spec, False)
                state.elapsed_s = time.perf_counter() - first_submit
                if on_progress is not None:
                    on_progress(state)
                if max_computed is not None and state.computed >= max_computed:
                    report.stopped_early = True
                    break
        except CodeVersionMismatchError as error:
            raise PneususError(f"{runner.description}: {error}; install the same pneusus-hil "
                               "on every worker") from None
    finally:
        if owned:
            runner.close()
    report.computed = state.computed
    report.lost = state.lost
    report.wall_time_s = time.perf_counter() - started
    return report


def choose_executor(
    scheduler: str | None,
    workers: int | None,
    *,
    tiny_s: float = 15.0,
) -> ExecutorFactory:
    """The executor factory of the command line.

    ``scheduler`` given: that cluster. Otherwise a ``LocalCluster`` of ``workers`` processes
    (default: every core), except in this process when ``workers`` is 1 or, with ``workers``
    not given, when the pending work is estimated below ``tiny_s`` (starting a cluster
    and importing the code in its workers costs 5-10 s here).
    """

    def factory(pending: Sequence[RunSpec]) -> Executor:
        if scheduler is not None:
            return DaskExecutor(address=scheduler)
        count = workers if workers is not None else available_cores()
        estimate_s = sum(spec.estimated_s for spec in pending)
        if count <= 1 or len(pending) <= 1 or (workers is None and estimate_s < tiny_s):
            return SerialExecutor()
        return DaskExecutor(workers=count)

    return factory


def status_counts(records: Mapping[str, RunRecord]) -> dict[str, int]:
    """How many records have each status."""
    counts: dict[str, int] = {}
    for record in records.values():
        counts[record.status] = counts.get(record.status, 0) + 1
    return counts


def describe(value: Any) -> str:
    """A short text of an axis value for tables and labels."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}={describe(v)}" for k, v in value.items()) + "}"
    return str(value)
