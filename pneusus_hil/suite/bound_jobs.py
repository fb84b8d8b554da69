"""The comfort bound of every road of a suite (``pneusus-hil suite --bound``), as independent
picklable jobs, and the share of the achievable improvement per road and controller.

A :class:`BoundJob` is a road case, a rate and the bound's settings; :func:`run_bound_job`
builds the scenario, runs the controllers for the warm start and solves the bound
(:func:`pneusus_hil.bound.run.compute_bound`). A failed bound is a result with NaN KPIs and the
solver's message, never an exception, so one road cannot stop a suite.

:func:`add_bound_rows` turns the results into suite rows (controller ``"bound"``) and gives
every controller row ``share_of_achievable`` = (Wk_passive - Wk) / (Wk_passive - Wk_bound) on
the same road and rate: 0 is passive, 1 is the bound, negative is worse than passive; NaN for a
diverged run, a failed bound or a road where the bound does not improve on passive.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
from pneusus_hil.bound.problem import BoundError, BoundSettings
from pneusus_hil.bound.run import compute_bound, share_of_achievable
from pneusus_hil.suite.definition import RoadCase
from pneusus_hil.suite.runner import COMFORT_KPI, REFERENCE_CONTROLLER

BOUND_CONTROLLER = "bound"
SHARE_COLUMN = "share_of_achievable"


@dataclass(frozen=True)
class BoundJob:
    """The bound of one road at one rate (Hz) with ``settings``."""

    case: RoadCase
    rate_hz: float
    settings: BoundSettings = field(default_factory=BoundSettings)


@dataclass
class BoundJobResult:
    """What one bound job produced (SI; NaN KPIs when it failed).

    Attributes:
        case, group, rate_hz: what was bounded.
        kpis: the bound's KPIs.
        failure: the solver's one-line message, empty on success.
        improved: the optimum beat its warm start (else the warm start's value is kept).
        warm_start: the controller the solver started from.
        note: how to read the value.
        iterations, status, solve_wall_time_s: solver statistics.
        wall_time_s: the whole job on this machine.
    """

    case: str
    group: str
    rate_hz: float
    kpis: dict[str, float]
    failure: str = ""
    improved: bool = False
    warm_start: str = ""
    note: str = ""
    iterations: int = 0
    status: str = ""
    solve_wall_time_s: float = math.nan
    wall_time_s: float = 0.0


def run_bound_job(job: BoundJob) -> BoundJobResult:
    """Run one bound job (pure apart from the wall times it reports)."""
    started = time.perf_counter()
    scenario = job.case.scenario()
    try:
        result = compute_bound(scenario, job.rate_hz, job.settings)
    except BoundError as error:
        return BoundJobResult(job.case.name, job.case.group, job.rate_hz,
                              dict.fromkeys(KPI_DESCRIPTIONS, math.nan), failure=str(error),
                              wall_time_s=time.perf_counter() - started)
    return BoundJobResult(
        case=job.case.name,
        group=job.case.group,
        rate_hz=job.rate_hz,
        kpis=dict(result.kpis),
        improved=result.improved,
        warm_start=result.warm_start,
        note=result.note,
        iterations=result.statistics.iterations,
        status=result.statistics.status,
        solve_wall_time_s=result.statistics.solve_wall_time_s,
        wall_time_s=time.perf_counter() - started,
    )


def run_bound_jobs(
    jobs: Sequence[BoundJob],
    workers: int = 1,
    progress: Callable[[int, int, BoundJobResult], None] | None = None,
) -> list[BoundJobResult]:
    """Run ``jobs`` (in ``workers`` processes if > 1); results in the order of ``jobs``."""
    total = len(jobs)
    if workers <= 1 or total <= 1:
        results = []
        for done, job in enumerate(jobs, start=1):
            results.append(run_bound_job(job))
            if progress is not None:
                progress(done, total, results[-1])
        return results
    ordered: list[BoundJobResult | None] = [None] * total
    with ProcessPoolExecutor(max_workers=workers) as executor:
        futures = {executor.submit(run_bound_job, job): i for i, job in enumerate(jobs)}
        for done, future in enumerate(as_completed(futures), start=1):
            ordered[futures[future]] = future.result()
            if progress is not None:
                progress(done, total, ordered[futures[future]])  # type: ignore[arg-type]
    return [result for result in ordered if result is not None]


def format_bound_progress(done: int, total: int, result: BoundJobResult) -> str:
    """``[done/total] bound on road @ rate: Wk, iterations, time`` (one stderr line)."""
    if result.failure:
        outcome = f"no bound ({result.failure})"
    else:
        outcome = (f"Wk RMS {result.kpis[COMFORT_KPI]:.4g} m/s^2 from {result.warm_start}, "
                   f"{result.iterations} iterations"
                   + ("" if result.improved else ", warm start kept"))
    return (f"[bound {done}/{total}] {result.case} @ {result.rate_hz:g} Hz: {outcome}; "
            f"{result.wall_time_s:.1f} s")


def add_bound_rows(rows: Sequence[dict[str, Any]],
                   results: Sequence[BoundJobResult]) -> list[dict[str, Any]]:
    """``rows`` with ``share_of_achievable`` on every row, plus one ``"bound"`` row per result
    (its own ``wk_change_vs_passive``, share 1, the solver's outcome in ``bound_note``)."""
    bounds = {(r.case, r.rate_hz): r for r in results}
    passive = {(row["case"], row["rate_hz"]): row for row in rows
               if row["controller"] == REFERENCE_CONTROLLER}
    out: list[dict[str, Any]] = []
    for row in rows:
        key = (row["case"], row["rate_hz"])
        bound = bounds.get(key)
        reference = passive.get(key)
        share = math.nan
        if bound is not None and reference is not None and not reference["diverged"] \
                and not row["diverged"]:
            share = share_of_achievable(reference[COMFORT_KPI], row[COMFORT_KPI],
                                        bound.kpis[COMFORT_KPI])
        out.append({**row, SHARE_COLUMN: share})
    for result in results:
        reference = passive.get((result.case, result.rate_hz))
        passive_wk = (reference[COMFORT_KPI] if reference is not None
                      and not reference["diverged"] else math.nan)
        wk = result.kpis[COMFORT_KPI]
        finite = math.isfinite(passive_wk) and passive_wk > 0.0 and math.isfinite(wk)
        out.append({
            "case": result.case,
            "group": result.group,
            "controller": BOUND_CONTROLLER,
            "rate_hz": result.rate_hz,
            "wk_change_vs_passive": wk / passive_wk - 1.0 if finite else math.nan,
            "funnel_replans": math.nan,
            "diverged": 0.0,
            "divergence_reason": "",
            "wall_time_s": result.wall_time_s,
            **result.kpis,
            SHARE_COLUMN: 1.0 if finite and wk < passive_wk else math.nan,
            "bound_note": result.failure or result.note,
            "bound_improved": 1.0 if result.improved else 0.0,
            "bound_warm_start": result.warm_start,
            "bound_iterations": float(result.iterations),
            "bound_solve_wall_time_s": result.solve_wall_time_s,
        })
    return out
