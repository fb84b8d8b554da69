"""The comfort bound of a scenario: warm start from the best controller, solve, replay, KPIs.

:func:`compute_bound` runs the registered controllers on the scenario (or takes the runs of a
comparison), takes the run with the lowest ISO 2631-1 Wk RMS that did not diverge (passive
included) as the warm start, solves the optimal control problem of
:mod:`pneusus_hil.bound.problem` and replays the optimal command open loop through the
emulator's :class:`~plant_emulator.stepper.PlantStepper` at the same rate. The bound's KPIs are
those of the replay, computed by the same :func:`~pneusus_hil.sim.comparison.plant_kpis` as
every run's.

Honesty rules: the replayed Wk RMS must agree with the optimiser's within
:data:`REPLAY_TOLERANCE` and the replay must not diverge, or there is no bound
(:class:`~pneusus_hil.bound.problem.BoundError`). If IPOPT's local optimum is worse than the
warm start (possible: the problem is not convex, and the cost carries a small rate penalty),
the warm start's value is reported as the bound and the result says so (``improved`` False).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plant_emulator.stepper import PlantStepper
from pneusus_hil.analysis.kpi import COMFORT_METRICS
from pneusus_hil.bound.plant import OptimisablePlant, optimisable_plant
from pneusus_hil.bound.problem import (
    BoundError,
    BoundSettings,
    Report,
    SolverStatistics,
    WarmStart,
    solve_bound,
)
from pneusus_hil.control.registry import CONTROLLER_NAMES
from pneusus_hil.sim.closed_loop import RunResult
from pneusus_hil.sim.comparison import (
    Comparison,
    format_value,
    markdown_table,
    plant_kpis,
    run_comparison,
)
from pneusus_hil.sim.scenario import Scenario

COMFORT_KPI = COMFORT_METRICS["iso_wk"]
REFERENCE_CONTROLLER = "passive"
REPLAY_TOLERANCE = 1e-3
"""Largest relative difference between the optimiser's and the replayed Wk RMS."""

STATE_COLUMNS: tuple[str, ...] = (
    "body_height_m", "body_velocity_m_s", "wheel_height_m", "wheel_velocity_m_s",
    "bellow_pressure_pa",
)
"""The paper plant's state columns; every plant's are its ``state_names`` (the physical
corner records its seven states among its run's columns)."""

#: Controllers never used as warm starts (known to diverge at once).
EXCLUDED_CONTROLLERS: tuple[str, ...] = ("proposed_paper_literal",)


def warm_start_candidates() -> tuple[str, ...]:
    """Every registered controller (passive first) except :data:`EXCLUDED_CONTROLLERS`."""
    return (REFERENCE_CONTROLLER, *(name for name in CONTROLLER_NAMES
                                    if name not in (REFERENCE_CONTROLLER,
                                                    *EXCLUDED_CONTROLLERS)))


@dataclass
class BoundResult:
    """The bound of one scenario at one rate (SI).

    Attributes:
        scenario, rate_hz: what was bounded.
        kpis: the bound's KPIs (of the replayed optimum; of the warm start if not improved).
        series: the replayed optimal run (plant columns and ``tracking_error_m``).
        optimiser_wk_m_s2: the optimiser's own Wk RMS (sqrt(mean y^2)).
        improved: whether the optimum is at least as good as the warm start.
        note: one line on how to read the value (always set).
        warm_start: the controller whose run started the solver.
        controller_kpis: KPIs of every controller run (passive included), by name.
        controller_series: the runs of passive and the warm start (for figures).
        diverged: controllers whose runs diverged, with the time in s.
        statistics: IPOPT statistics.
        settings: the formulation's settings.
        voltage_bound_v: u_B of the run in V.
        rate_penalty_share: the rate penalty's share of the cost at the optimum.
        active_limits: nodes at a limit, per limit.
        wall_time_s: the whole computation (controller runs, build, solve, replay), s.
    """

    scenario: str
    rate_hz: float
    kpis: dict[str, float]
    series: dict[str, np.ndarray]
    optimiser_wk_m_s2: float
    improved: bool
    note: str
    warm_start: str
    controller_kpis: dict[str, dict[str, float]]
    controller_series: dict[str, dict[str, np.ndarray]]
    diverged: dict[str, float]
    statistics: SolverStatistics
    settings: BoundSettings
    rate_penalty_share: float
    voltage_bound_v: float
    active_limits: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def wk_m_s2(self) -> float:
        """The bound's ISO 2631-1 Wk RMS in m/s^2."""
        return self.kpis[COMFORT_KPI]

    def change_vs_passive(self) -> float:
        """Wk_bound / Wk_passive - 1."""
        passive = self.controller_kpis.get(REFERENCE_CONTROLLER, {}).get(COMFORT_KPI, math.nan)
        return self.wk_m_s2 / passive - 1.0 if passive else math.nan

    def shares(self) -> dict[str, float]:
        """Share of the achievable improvement per controller (see :func:`share_of_achievable`)."""
        passive = self.controller_kpis.get(REFERENCE_CONTROLLER, {}).get(COMFORT_KPI, math.nan)
        return {
            name: (math.nan if name in self.diverged
                   else share_of_achievable(passive, kpis.get(COMFORT_KPI, math.nan),
                                            self.wk_m_s2))
            for name, kpis in self.controller_kpis.items()
        }


def share_of_achievable(passive: float, controller: float, bound: float) -> float:
    """(passive - controller) / (passive - bound): 0 is passive, 1 is the bound, negative is
    worse than passive; NaN when a value is missing or the bound does not improve on passive."""
    values = (passive, controller, bound)
    if not all(isinstance(v, float | int) and math.isfinite(v) for v in values):
        return math.nan
    achievable = passive - bound
    if achievable <= 0.0:
        return math.nan
    return (passive - controller) / achievable


def compute_bound(
    scenario: Scenario,
    rate_hz: float,
    settings: BoundSettings | None = None,
    controllers: Sequence[str] | None = None,
    comparison: Comparison | None = None,
    duration_s: float | None = None,
    report: Report | None = None,
) -> BoundResult:
    """The comfort bound of ``scenario`` at ``rate_hz`` (see the module docstring).

    ``controllers`` are run for the warm start (default :func:`warm_start_candidates`; passive
    always runs, it is the reference); the runs of ``comparison`` (same scenario, rate and
    duration) are reused instead of running them again. Raises :class:`BoundError`.
    """
    started = time.perf_counter()
    settings = settings or BoundSettings()
    period_s = 1.0 / rate_hz
    runs: dict[str, RunResult] = dict(comparison.runs) if comparison is not None else {}
    kpis: dict[str, dict[str, float]] = dict(comparison.kpis) if comparison is not None else {}
    wanted = list(controllers) if controllers is not None else list(warm_start_candidates())
    if REFERENCE_CONTROLLER not in wanted:
        wanted.insert(0, REFERENCE_CONTROLLER)
    missing = [name for name in wanted if name not in runs]
    if missing:
        if report is not None:
            report(f"running {len(missing)} controllers for the warm start")
        extra = run_comparison(scenario, missing, rate_hz, duration_s, report=report)
        runs.update(extra.runs)
        kpis.update(extra.kpis)
    diverged = {name: run.divergence_time_s for name, run in runs.items()
                if run.divergence_time_s is not None}
    ranked = sorted(
        (name for name in runs
         if name not in diverged and math.isfinite(kpis[name].get(COMFORT_KPI, math.nan))),
        key=lambda name: kpis[name][COMFORT_KPI])
    if not ranked:
        raise BoundError("every controller diverged on this scenario: no warm start")
    best = ranked[0]
    best_run = runs[best]
    stepper = PlantStepper(scenario, period_s, duration_s)
    warm = WarmStart(best, np.asarray(best_run.series["valve_voltage_v"], dtype=float),
                     np.array([best_run.series[name] for name in stepper.plant.state_names],
                              dtype=float))
    steps = stepper.step_count - 1
    if warm.states.shape[1] != steps + 1:
        raise BoundError(f"the warm-start run of {best} has {warm.states.shape[1]} rows, "
                          f"not {steps + 1}")
    if report is not None:
        report(f"warm start: {best} (Wk RMS {kpis[best][COMFORT_KPI]:.4g} m/s^2); "
               f"{steps} intervals of {period_s * 1e3:g} ms, {stepper.substeps} RK4 substeps each")
    plant = optimisable_plant(stepper.plant)
    solution = solve_bound(plant, stepper.state, period_s, steps, stepper.substeps,
                           scenario.controller.saturation_bound_v, warm, settings, report)
    series, divergence_time_s = replay(scenario, period_s, solution.voltage_v, duration_s)
    if divergence_time_s is not None:
        raise BoundError(f"the optimal command diverged at {divergence_time_s:.3f} s when "
                          "replayed through the emulator's plant; no bound")
    replayed = plant_kpis(series, scenario)
    replayed_wk = replayed[COMFORT_KPI] if settings.weighting == "iso_wk" else replayed[
        COMFORT_METRICS[settings.weighting]]
    if abs(replayed_wk - solution.weighted_rms_m_s2) > REPLAY_TOLERANCE * replayed_wk:
        raise BoundError(
            f"the optimal command replayed through the emulator gives {replayed_wk:.6g} m/s^2, "
            f"the optimiser claimed {solution.weighted_rms_m_s2:.6g}: the problem is not the "
            "emulator's; no bound")
    best_wk = kpis[best][COMFORT_KPI]
    improved = replayed[COMFORT_KPI] <= best_wk
    violation = warm_start_violation(plant, warm, kpis[best], settings, scenario, period_s)
    if improved or violation:
        result_kpis, result_series = replayed, series
        note = (f"the best ride found with full preview of road and load: a local optimum of "
                f"a non-convex problem started from {best}, an estimate of the limit, not a "
                "proof")
        if not improved:
            note += (f"; it is above its warm start {best} ({best_wk:.4g} m/s^2), which "
                     f"violates {violation}, so it bounds only controllers that keep the "
                     "constraints")
    else:
        result_kpis = dict(kpis[best])
        result_series = {name: np.asarray(values) for name, values in best_run.series.items()}
        note = (f"IPOPT's local optimum (Wk RMS {replayed[COMFORT_KPI]:.4g} m/s^2) is worse than "
                f"its warm start {best} ({best_wk:.4g}); the bound reported is the warm start's")
    if report is not None:
        report(f"bound: Wk RMS {result_kpis[COMFORT_KPI]:.4g} m/s^2 "
               f"({'optimum' if improved else 'warm start kept'}), IPOPT "
               f"{solution.statistics.status} in {solution.statistics.iterations} iterations, "
               f"{solution.statistics.solve_wall_time_s:.1f} s")
    keep = {REFERENCE_CONTROLLER, best}
    return BoundResult(
        scenario=scenario.name,
        rate_hz=rate_hz,
        kpis=result_kpis,
        series=result_series,
        optimiser_wk_m_s2=solution.weighted_rms_m_s2,
        improved=improved,
        note=note,
        warm_start=best,
        controller_kpis={name: dict(kpis[name]) for name in runs},
        controller_series={name: runs[name].series for name in keep if name in runs},
        diverged=diverged,
        statistics=solution.statistics,
        settings=settings,
        rate_penalty_share=solution.rate_penalty_share,
        voltage_bound_v=scenario.controller.saturation_bound_v,
        active_limits=solution.active_limits,
        wall_time_s=time.perf_counter() - started,
    )


def warm_start_violation(plant: OptimisablePlant, warm: WarmStart, kpis: Mapping[str, float],
                         settings: BoundSettings, scenario: Scenario, period_s: float) -> str:
    """Which constraint of the problem the warm-start run violates ("" if none): the plant's
    physical limits, and |RSD| <= 1 after the skip or |RTF| <= 1 when they are imposed."""
    from plant_emulator.ops import SCALAR_OPS

    limits = plant.physical_limits()
    for k in range(1, warm.states.shape[1]):
        values = plant.path_values(SCALAR_OPS, warm.states[:, k])
        for limit, value in zip(limits, values, strict=True):
            if not limit.lower <= value <= limit.upper:
                return f"{limit.name} in [{limit.lower:g}, {limit.upper:g}] at {k * period_s:g} s"
    if settings.constrain_rsd and kpis.get("max_abs_rsd_after_skip", 0.0) > 1.0:
        return "|RSD| <= 1"
    if settings.constrain_rtf and kpis.get("max_abs_rtf", 0.0) >= 1.0:
        return "|RTF| <= 1"
    return ""


def replay(scenario: Scenario, period_s: float, voltage_v: np.ndarray,
           duration_s: float | None = None) -> tuple[dict[str, np.ndarray], float | None]:
    """Open-loop run of ``voltage_v`` (one value per period, held) through the emulator's
    :class:`PlantStepper`; the series (with ``tracking_error_m``) and the divergence time."""
    stepper = PlantStepper(scenario, period_s, duration_s)
    while not stepper.finished and stepper.check():
        stepper.advance(float(voltage_v[stepper.index]))
    series = stepper.series()
    series["tracking_error_m"] = series["body_height_m"] - scenario.controller.desired_height_m
    return series, stepper.divergence_time_s


# --- outputs ----------------------------------------------------------------------------------

SUMMARY_KPIS: tuple[str, ...] = (
    "rms_acceleration_iso_wk_m_s2",
    "rms_acceleration_paper_w_m_s2",
    "rms_body_displacement_m",
    "max_abs_rsd",
    "max_abs_rsd_after_skip",
    "max_abs_rtf",
    "rms_valve_voltage_v",
    "total_variation_valve_voltage_v",
    "saturated_fraction",
)


def result_table(result: BoundResult, keys: Sequence[str] = SUMMARY_KPIS) -> str:
    """Markdown: passive, the warm start and the bound, one row per KPI, plus the change
    against passive."""
    columns: dict[str, Mapping[str, float]] = {
        REFERENCE_CONTROLLER: result.controller_kpis[REFERENCE_CONTROLLER]}
    if result.warm_start != REFERENCE_CONTROLLER:
        columns[f"best controller ({result.warm_start})"] = result.controller_kpis[
            result.warm_start]
    columns["bound"] = result.kpis
    table = markdown_table(columns, keys)
    passive = result.controller_kpis[REFERENCE_CONTROLLER][COMFORT_KPI]
    changes = [format_percent(kpis[COMFORT_KPI] / passive - 1.0) for kpis in columns.values()]
    return table + "\n| Wk change vs passive | " + " | ".join(changes) + " |"


def share_table(result: BoundResult) -> str:
    """Markdown: every controller's Wk, change against passive and share of the achievable
    improvement (passive - controller) / (passive - bound)."""
    passive = result.controller_kpis[REFERENCE_CONTROLLER][COMFORT_KPI]
    shares = result.shares()
    lines = ["| controller | Wk RMS m/s^2 | change vs passive | share of achievable |",
             "|---|---:|---:|---:|"]
    for name, kpis in result.controller_kpis.items():
        wk = kpis.get(COMFORT_KPI, math.nan)
        if name in result.diverged:
            lines.append(f"| {name} | diverged at {result.diverged[name]:.3f} s | - | - |")
            continue
        lines.append(f"| {name} | {format_value(wk)} | {format_percent(wk / passive - 1.0)} | "
                     f"{format_percent(shares[name])} |")
    lines.append(f"| **bound** | {format_value(result.wk_m_s2)} | "
                 f"{format_percent(result.change_vs_passive())} | 100 % |")
    return "\n".join(lines)


def format_percent(value: float) -> str:
    """``-36 %`` (never ``-0 %``); a dash for NaN."""
    if not math.isfinite(value):
        return "-"
    text = f"{100.0 * value:.0f}"
    return f"{'0' if text == '-0' else text} %"


def statistics_line(result: BoundResult) -> str:
    """One line of solver statistics."""
    s = result.statistics
    return (f"IPOPT {s.status}: {s.iterations} iterations, solve {s.solve_wall_time_s:.1f} s, "
            f"build {s.build_wall_time_s:.1f} s ({'compiled' if s.compiled else 'interpreted'} "
            f"interval map), {s.variables} variables, {s.equality_constraints} equality and "
            f"{s.inequality_constraints} inequality constraints; rate penalty "
            f"{100.0 * result.rate_penalty_share:.2g} % of the cost; total "
            f"{result.wall_time_s:.1f} s")


def result_json(result: BoundResult) -> dict[str, Any]:
    """A JSON-ready summary (NaN as null)."""

    def clean(values: Mapping[str, float]) -> dict[str, float | None]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in values.items()}

    return {
        "scenario": result.scenario,
        "rate_hz": result.rate_hz,
        "bound": clean(result.kpis),
        "bound_wk_change_vs_passive": _none_if_nan(result.change_vs_passive()),
        "optimiser_wk_m_s2": result.optimiser_wk_m_s2,
        "improved_on_warm_start": result.improved,
        "note": result.note,
        "warm_start": result.warm_start,
        "controllers": {name: clean(kpis) for name, kpis in result.controller_kpis.items()},
        "share_of_achievable": clean(result.shares()),
        "diverged": result.diverged,
        "solver": result.statistics.as_dict(),
        "rate_penalty_share": result.rate_penalty_share,
        "voltage_bound_v": result.voltage_bound_v,
        "active_limits": result.active_limits,
        "settings": asdict(result.settings),
        "wall_time_s": result.wall_time_s,
    }


def _none_if_nan(value: float) -> float | None:
    return None if not math.isfinite(value) else value


def write_bound(result: BoundResult, out_dir: Path) -> list[Path]:
    """Write ``bound.csv`` (the optimal u(t) and the replayed states), ``bound.json``,
    ``bound.md`` and ``bound.png``; return the paths."""
    from pneusus_hil.bound.figures import write_bound_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "bound.csv"
    names = list(result.series)
    matrix = np.column_stack([result.series[name] for name in names])
    np.savetxt(csv_path, matrix, delimiter=",", header=",".join(names), comments="",
               fmt="%.10g")
    json_path = out_dir / "bound.json"
    json_path.write_text(json.dumps(result_json(result), indent=2, allow_nan=False) + "\n")
    markdown_path = out_dir / "bound.md"
    markdown_path.write_text(
        f"# Comfort bound, scenario `{result.scenario}`, {result.rate_hz:g} Hz\n\n"
        f"{result.note}.\n\n{result_table(result)}\n\n{share_table(result)}\n\n"
        f"{statistics_line(result)}\n")
    figure_path = write_bound_figure(result, out_dir / "bound.png")
    return [csv_path, json_path, markdown_path, figure_path]
