"""Running a suite: independent, picklable jobs executed by one function.

A :class:`SuiteJob` is a road case (a scenario spec), a controller name and a rate; :func:`run_job`
builds the scenario and the controller, runs the closed loop in simulated time and returns the
KPIs as a :class:`JobResult`. Nothing is shared between jobs, so they can run in any order, in
this process or in worker processes (``workers > 1`` uses :mod:`concurrent.futures`), or later on
a cluster scheduler with the same two objects.

After the runs, :func:`suite_rows` adds the comparison with passive on the same road and rate:
``wk_change_vs_passive`` = Wk / Wk_passive - 1 (the ISO 2631-1 Wk weighted RMS body
acceleration), and ``funnel_replans`` if the KPIs provide it (NaN otherwise).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.suite.definition import RoadCase, SuiteDefinition

REFERENCE_CONTROLLER = "passive"
COMFORT_KPI = "rms_acceleration_iso_wk_m_s2"
REPLAN_KPI = "funnel_replans"


@dataclass(frozen=True)
class SuiteJob:
    """One run: a road case, a controller name and a control rate in Hz."""

    case: RoadCase
    controller: str
    rate_hz: float


@dataclass
class JobResult:
    """What one run produced (SI units; NaN where a KPI does not exist).

    Attributes:
        case, group, controller, rate_hz: what was run.
        kpis: every KPI of :func:`pneusus_hil.analysis.kpi.compute_kpis`.
        divergence_time_s: when the run diverged, None if it did not.
        divergence_reason: why (empty if it did not).
        wall_time_s: how long the run took on this machine.
    """

    case: str
    group: str
    controller: str
    rate_hz: float
    kpis: dict[str, float]
    divergence_time_s: float | None = None
    divergence_reason: str = ""
    wall_time_s: float = 0.0


def run_job(job: SuiteJob) -> JobResult:
    """Run one job in simulated time (pure apart from the wall time it reports)."""
    started = time.perf_counter()
    scenario = job.case.scenario()
    controller = make_controller(job.controller, scenario.controller, job.rate_hz)
    result = run_closed_loop(scenario, controller, job.rate_hz)
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    return JobResult(
        case=job.case.name,
        group=job.case.group,
        controller=job.controller,
        rate_hz=job.rate_hz,
        kpis=kpis,
        divergence_time_s=result.divergence_time_s,
        divergence_reason=result.divergence_reason,
        wall_time_s=time.perf_counter() - started,
    )


def plan_jobs(
    definition: SuiteDefinition, controllers: Sequence[str], rates_hz: Sequence[float]
) -> list[SuiteJob]:
    """Every (rate, road, controller) job; passive is always included as the reference."""
    names = [REFERENCE_CONTROLLER, *(n for n in controllers if n != REFERENCE_CONTROLLER)]
    return [
        SuiteJob(case, name, float(rate))
        for rate in rates_hz
        for case in definition.cases
        for name in names
    ]


ProgressReport = Callable[[int, int, JobResult], None]
"""Called after every finished job with (done, total, result)."""


def run_jobs(
    jobs: Sequence[SuiteJob], workers: int = 1, progress: ProgressReport | None = None
) -> list[JobResult]:
    """Run ``jobs`` (in ``workers`` processes if > 1); results in the order of ``jobs``."""
    if workers < 1:
        raise ValueError(f"the number of workers must be at least 1, not {workers!r}")
    total = len(jobs)
    if workers == 1 or total <= 1:
        results = []
        for done, job in enumerate(jobs, start=1):
            results.append(run_job(job))
            if progress is not None:
                progress(done, total, results[-1])
        return results
    ordered: list[JobResult | None] = [None] * total
    with ProcessPoolExecutor(max_workers=workers) as executor:
        futures = {executor.submit(run_job, job): index for index, job in enumerate(jobs)}
        for done, future in enumerate(as_completed(futures), start=1):
            ordered[futures[future]] = future.result()
            if progress is not None:
                progress(done, total, ordered[futures[future]])  # type: ignore[arg-type]
    return [result for result in ordered if result is not None]


def format_progress(done: int, total: int, elapsed_s: float, result: JobResult) -> str:
    """``[done/total] controller on road @ rate: run time, elapsed, ETA`` (one stderr line)."""
    remaining_s = elapsed_s / done * (total - done) if done else math.nan
    note = f", diverged at {result.divergence_time_s:.3f} s" if result.divergence_time_s else ""
    return (
        f"[{done}/{total}] {result.controller} on {result.case} @ {result.rate_hz:g} Hz: "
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
    ``diverged`` is 1.0 or 0.0; ``funnel_replans`` is the KPI of that name or NaN.
    """
    results = list(results)
    reference = {
        (r.case, r.rate_hz): r.kpis.get(COMFORT_KPI, math.nan)
        if r.divergence_time_s is None else math.nan
        for r in results
        if r.controller == REFERENCE_CONTROLLER
    }
    rows = []
    for result in results:
        passive_wk = reference.get((result.case, result.rate_hz), math.nan)
        wk = result.kpis.get(COMFORT_KPI, math.nan)
        change = wk / passive_wk - 1.0 if passive_wk and math.isfinite(passive_wk) else math.nan
        rows.append(
            {
                "case": result.case,
                "group": result.group,
                "controller": result.controller,
                "rate_hz": result.rate_hz,
                "wk_change_vs_passive": change,
                "funnel_replans": float(result.kpis.get(REPLAN_KPI, math.nan)),
                "diverged": 0.0 if result.divergence_time_s is None else 1.0,
                "divergence_reason": result.divergence_reason,
                "wall_time_s": result.wall_time_s,
                **result.kpis,
            }
        )
    return rows
