"""Running a suite: independent, picklable jobs executed by the sweep engine.

A :class:`SuiteJob` is a road case (a scenario spec), a controller name and a rate. Every job
becomes a :class:`~pneusus_hil.sweep.run.RunSpec` keyed by the content hash of its resolved
scenario, controller, rate and code version, and :func:`run_jobs` executes them through
:func:`pneusus_hil.sweep.engine.execute`, the one code path of sweeps and suites: in this
process (``workers == 1`` or a tiny suite) or on a Dask ``LocalCluster`` of ``workers``
processes on 127.0.0.1. Given a store (:class:`~pneusus_hil.sweep.store.DirectoryStore`), a
suite started again reuses every run it already has. A run that raises is a result with
``error`` set (NaN KPIs), not a failed suite. :func:`run_job` runs one job in this process.

With ``sensor_path`` a job runs through the daemon's measurement and command paths
(:func:`pneusus_hil.sim.hil_reference.run_hil_reference`: the heights and the pressure as the
wire quantises them, the model-based estimator, the nominal mass, the safety gate) instead of
on the true states; :func:`plan_jobs` then adds such a run next to every full-state run of a
controller (passive uses no measurement: it runs once).

After the runs, :func:`suite_rows` adds the comparison with passive on the same road and rate:
``wk_change_vs_passive`` = Wk / Wk_passive - 1 (the ISO 2631-1 Wk weighted RMS body
acceleration), and ``funnel_replans`` if the KPIs provide it (NaN otherwise); a sensor-path row
also gets ``wk_change_vs_full_state`` = Wk / Wk of the same controller's full-state run - 1,
and its KPIs include the velocity-estimation errors.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
from pneusus_hil.suite.definition import RoadCase, SuiteDefinition
from pneusus_hil.sweep.engine import (
    DaskExecutor,
    Executor,
    SerialExecutor,
    estimate_run_s,
    execute,
)
from pneusus_hil.sweep.identity import code_version, flatten_scenario, run_key
from pneusus_hil.sweep.run import (
    FULL_STATE,
    SENSOR_PATH,
    SENSOR_PATH_COST,
    STATUS_ERROR,
    STATUS_LOST,
    RunRecord,
    RunSpec,
    keyed_scenario,
    run_one,
)
from pneusus_hil.sweep.store import MemoryStore, ResultStore

TINY_SUITE_S = 15.0
"""Estimated work (s) below which a suite runs in this process whatever ``workers`` says
(starting a local cluster and importing the code in its workers costs 5-10 s here)."""

REFERENCE_CONTROLLER = "passive"
COMFORT_KPI = "rms_acceleration_iso_wk_m_s2"
REPLAN_KPI = "funnel_replans"

@dataclass(frozen=True)
class SuiteJob:
    """One run: a road case, a controller name, a control rate in Hz and whether it runs
    through the daemon's measurement path (``sensor_path``) or on the true states."""

    case: RoadCase
    controller: str
    rate_hz: float
    sensor_path: bool = False

    @property
    def measurement_path(self) -> str:
        """:data:`SENSOR_PATH` or :data:`FULL_STATE`."""
        return SENSOR_PATH if self.sensor_path else FULL_STATE


@dataclass
class JobResult:
    """What one run produced (SI units; NaN where a KPI does not exist).

    Attributes:
        case, group, controller, rate_hz: what was run.
        measurement_path: :data:`FULL_STATE` or :data:`SENSOR_PATH`.
        kpis: every KPI of :func:`pneusus_hil.analysis.kpi.compute_kpis`.
        divergence_time_s: when the run diverged, None if it did not.
        divergence_reason: why (empty if it did not).
        wall_time_s: how long the run took on this machine.
        error: the exception of a run that raised (or whose task was lost), in one line;
            empty otherwise.
    """

    case: str
    group: str
    controller: str
    rate_hz: float
    kpis: dict[str, float]
    divergence_time_s: float | None = None
    divergence_reason: str = ""
    wall_time_s: float = 0.0
    error: str = ""
    measurement_path: str = FULL_STATE


def job_spec(job: SuiteJob, version: Mapping[str, str] | None = None) -> RunSpec:
    """The engine's :class:`RunSpec` of ``job`` (the case is built and validated here); a
    sensor-path run's key also names its measurement path (a full-state run's key is what it
    was before the sensor path existed)."""
    scenario = job.case.scenario()
    resolved = keyed_scenario(flatten_scenario(scenario), job.sensor_path)
    key = run_key(resolved, job.controller, job.rate_hz,
                  code_version() if version is None else version)
    return RunSpec(key=key, scenario=dict(job.case.spec), controller=job.controller,
                   rate_hz=job.rate_hz, name=job.case.name,
                   estimated_s=estimate_run_s(scenario.duration_s, job.rate_hz)
                   * (SENSOR_PATH_COST if job.sensor_path else 1.0),
                   sensor_path=job.sensor_path)


def job_result(job: SuiteJob, record: RunRecord) -> JobResult:
    """A :class:`JobResult` from the engine's record of ``job``."""
    kpis = dict(record.kpis)
    if record.status in (STATUS_ERROR, STATUS_LOST):
        kpis = {name: math.nan for name in KPI_DESCRIPTIONS}
    return JobResult(
        case=job.case.name,
        group=job.case.group,
        controller=job.controller,
        rate_hz=job.rate_hz,
        kpis=kpis,
        divergence_time_s=record.divergence_time_s,
        divergence_reason=record.divergence_reason,
        wall_time_s=record.wall_time_s,
        error=record.error,
        measurement_path=job.measurement_path,
    )


def run_job(job: SuiteJob) -> JobResult:
    """Run one job in this process, in simulated time (pure apart from the wall time it
    reports)."""
    return job_result(job, run_one(job_spec(job)))


def plan_jobs(
    definition: SuiteDefinition, controllers: Sequence[str], rates_hz: Sequence[float],
    sensor_path: bool = False,
) -> list[SuiteJob]:
    """Every (rate, road, controller) job; passive is always included as the reference. With
    ``sensor_path`` every controller but passive also runs through the measurement path,
    right after its full-state run."""
    names = [REFERENCE_CONTROLLER, *(n for n in controllers if n != REFERENCE_CONTROLLER)]
    return [
        SuiteJob(case, name, float(rate), through_sensors)
        for rate in rates_hz
        for case in definition.cases
        for name in names
        for through_sensors in ((False, True) if sensor_path and name != REFERENCE_CONTROLLER
                                else (False,))
    ]


ProgressReport = Callable[[int, int, JobResult], None]
"""Called after every finished job with (done, total, result)."""


def run_jobs(
    jobs: Sequence[SuiteJob],
    workers: int = 1,
    progress: ProgressReport | None = None,
    store: ResultStore | None = None,
) -> list[JobResult]:
    """Run ``jobs`` through the sweep engine; results in the order of ``jobs``.

    ``workers > 1`` uses a Dask ``LocalCluster`` of that many processes unless the work not
    yet in ``store`` is tiny (:data:`TINY_SUITE_S`); ``store`` (default: this call only) keeps
    every finished run and supplies the ones it already has.
    """
    if workers < 1:
        raise ValueError(f"the number of workers must be at least 1, not {workers!r}")
    version = code_version()
    specs = [job_spec(job, version) for job in jobs]
    jobs_by_key: dict[str, list[int]] = {}
    for index, spec in enumerate(specs):
        jobs_by_key.setdefault(spec.key, []).append(index)
    total = len(jobs)
    done = 0

    def on_record(record: RunRecord, spec: RunSpec, reused: bool) -> None:
        nonlocal done
        for index in jobs_by_key[spec.key]:
            done += 1
            if progress is not None:
                progress(done, total, job_result(jobs[index], record))

    def executor(pending: Sequence[RunSpec]) -> Executor:
        estimate_s = sum(spec.estimated_s for spec in pending)
        if workers == 1 or len(pending) <= 1 or estimate_s < TINY_SUITE_S:
            return SerialExecutor()
        return DaskExecutor(workers=workers)

    report = execute(specs, store if store is not None else MemoryStore(), executor, version,
                     on_record=on_record)
    return [job_result(job, report.records[spec.key]) for job, spec in zip(jobs, specs,
                                                                           strict=True)]


def format_progress(done: int, total: int, elapsed_s: float, result: JobResult) -> str:
    """``[done/total] controller on road @ rate: run time, elapsed, ETA`` (one stderr line)."""
    remaining_s = elapsed_s / done * (total - done) if done else math.nan
    note = f", diverged at {result.divergence_time_s:.3f} s" if result.divergence_time_s else ""
    if result.error:
        note = f", failed: {result.error}"
    path = " (sensor path)" if result.measurement_path == SENSOR_PATH else ""
    return (
        f"[{done}/{total}] {result.controller}{path} on {result.case} @ {result.rate_hz:g} Hz: "
        f"{result.wall_time_s:.2f} s{note}; elapsed {_duration(elapsed_s)}, "
        f"ETA {_duration(remaining_s)}"
    )


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    if seconds < 60.0:
        return f"{seconds:.0f} s"
    return f"{int(seconds // 60)} min {seconds % 60:02.0f} s"


def suite_rows(results: Iterable[JobResult]) -> list[dict[str, Any]]:
    """One flat row per result: what was run, the comparison with passive and every KPI.

    ``wk_change_vs_passive`` is NaN when passive's Wk on that road and rate is missing or 0, or
    when passive itself diverged there (its Wk then covers a different time span);
    ``diverged`` is 1.0 or 0.0; ``funnel_replans`` is the KPI of that name or NaN. Sensor-path
    rows (``measurement_path``) get ``wk_change_vs_full_state`` on the same terms against
    the same controller's full-state row (passive's full-state run is the reference of both).
    """
    results = list(results)
    reference = {
        (r.case, r.rate_hz): _comfort(r)
        for r in results
        if r.controller == REFERENCE_CONTROLLER and r.measurement_path == FULL_STATE
    }
    full_state = {
        (r.case, r.rate_hz, r.controller): _comfort(r)
        for r in results
        if r.measurement_path == FULL_STATE
    }
    sensor_rows = any(r.measurement_path == SENSOR_PATH for r in results)
    rows = []
    for result in results:
        wk = result.kpis.get(COMFORT_KPI, math.nan)
        change = _change(wk, reference.get((result.case, result.rate_hz), math.nan))
        extra: dict[str, Any] = {}
        if sensor_rows:
            extra["wk_change_vs_full_state"] = (
                _change(_comfort(result), full_state.get(
                    (result.case, result.rate_hz, result.controller), math.nan))
                if result.measurement_path == SENSOR_PATH else math.nan)
        rows.append(
            {
                "case": result.case,
                "group": result.group,
                "controller": result.controller,
                "measurement_path": result.measurement_path,
                "rate_hz": result.rate_hz,
                "wk_change_vs_passive": change,
                **extra,
                "funnel_replans": float(result.kpis.get(REPLAN_KPI, math.nan)),
                "diverged": 0.0 if result.divergence_time_s is None else 1.0,
                "divergence_reason": result.divergence_reason,
                "wall_time_s": result.wall_time_s,
                **({"error": result.error} if result.error else {}),
                **result.kpis,
            }
        )
    return rows


def _comfort(result: JobResult) -> float:
    """Wk of a run that did not diverge (NaN otherwise: it covers a different time span)."""
    return result.kpis.get(COMFORT_KPI, math.nan) if result.divergence_time_s is None else math.nan


def _change(value: float, reference: float) -> float:
    """value / reference - 1, NaN when the reference is missing, 0 or not finite."""
    return value / reference - 1.0 if reference and math.isfinite(reference) else math.nan
