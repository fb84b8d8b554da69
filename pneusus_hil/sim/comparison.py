"""Run several controllers on one scenario and tabulate their KPIs (the paper's comparison)."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS, KpiSettings, compute_kpis
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import MeasurementPath, RunResult, run_closed_loop
from pneusus_hil.sim.scenario import Scenario

#: KPIs shown in the printed table, in this order (all are in the JSON).
TABLE_KPIS: tuple[str, ...] = (
    "rms_acceleration_iso_wk_m_s2",
    "rms_acceleration_paper_w_m_s2",
    "rms_body_displacement_m",
    "peak_body_displacement_m",
    "max_abs_rsd_after_skip",
    "max_abs_rtf",
    "ppf_violation_samples",
    "ppf_min_margin_m",
    "settling_time_s",
    "rms_valve_voltage_v",
    "total_variation_valve_voltage_v",
    "saturated_fraction",
    "divergence_time_s",
)


@dataclass
class Comparison:
    """Runs and KPIs of a comparison, keyed by controller name."""

    scenario: str
    rate_hz: float
    runs: dict[str, RunResult]
    kpis: dict[str, dict[str, float]]


def kpi_settings_for(scenario: Scenario) -> KpiSettings:
    """KPI settings from the scenario's funnel and saturation bound."""
    return KpiSettings(
        performance=scenario.controller.performance,
        saturation_bound_v=scenario.controller.saturation_bound_v,
    )


def plant_kpis(
    series: Mapping[str, np.ndarray], scenario: Scenario, divergence_time_s: float | None = None
) -> dict[str, float]:
    """``compute_kpis`` of true-state series (an emulator's or a bench's), with the true
    tracking error x1 - x_d (m), so they are measured as an offline run is."""
    columns = dict(series)
    columns["tracking_error_m"] = (
        np.asarray(series["body_height_m"], dtype=float) - scenario.controller.desired_height_m
    )
    return compute_kpis(columns, kpi_settings_for(scenario), divergence_time_s)


def run_comparison(
    scenario: Scenario,
    controllers: Sequence[str],
    rate_hz: float,
    duration_s: float | None = None,
    measurement_path_factory: Callable[[], MeasurementPath] | None = None,
    report: Callable[[str], None] | None = None,
) -> Comparison:
    """Simulate every controller in ``controllers`` and compute its KPIs."""
    settings = kpi_settings_for(scenario)
    runs: dict[str, RunResult] = {}
    kpis: dict[str, dict[str, float]] = {}
    for position, name in enumerate(controllers, start=1):
        started = time.perf_counter()
        controller = make_controller(name, scenario.controller, rate_hz)
        path = measurement_path_factory() if measurement_path_factory else None
        result = run_closed_loop(scenario, controller, rate_hz, path, duration_s)
        runs[name] = result
        kpis[name] = compute_kpis(result.series, settings, result.divergence_time_s)
        if report is not None:
            note = (
                f" diverged at {result.divergence_time_s:.3f} s ({result.divergence_reason})"
                if result.divergence_time_s is not None
                else ""
            )
            report(
                f"[{position}/{len(controllers)}] {name}: "
                f"{time.perf_counter() - started:.2f} s{note}"
            )
    return Comparison(scenario.name, rate_hz, runs, kpis)


def format_value(value: float) -> str:
    """Compact, aligned-friendly number formatting (NaN as a dash)."""
    if isinstance(value, float) and math.isnan(value):
        return "-"
    if float(value).is_integer() and abs(value) < 1e6:
        return f"{int(value)}"
    return f"{value:.4g}"


def markdown_table(
    kpis: Mapping[str, Mapping[str, float]], keys: Sequence[str] = TABLE_KPIS
) -> str:
    """A Markdown table with one row per KPI and one column per controller."""
    names = list(kpis)
    lines = [
        "| KPI | " + " | ".join(names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    for key in keys:
        cells = [format_value(kpis[name].get(key, float("nan"))) for name in names]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_comparison(comparison: Comparison, out_dir: Path, settings: KpiSettings) -> list[Path]:
    """Write kpis.md, kpis.json and the figures; return the paths written."""
    from pneusus_hil.analysis.figures import write_figures

    out_dir.mkdir(parents=True, exist_ok=True)
    markdown_path = out_dir / "kpis.md"
    header = f"KPIs, scenario `{comparison.scenario}`, control rate {comparison.rate_hz:g} Hz\n\n"
    legend = "\n".join(f"- `{key}`: {KPI_DESCRIPTIONS[key]}" for key in TABLE_KPIS)
    markdown_path.write_text(header + markdown_table(comparison.kpis) + "\n\n" + legend + "\n")
    json_path = out_dir / "kpis.json"
    json_path.write_text(json.dumps(_json_ready(comparison.kpis), indent=2, allow_nan=False) + "\n")
    figures = write_figures({n: r.series for n, r in comparison.runs.items()}, settings, out_dir)
    return [markdown_path, json_path, *figures]


def write_series_csv(result: RunResult, path: Path) -> Path:
    """Write every recorded series of a run as CSV with a header row (SI units in the names)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.series)
    matrix = np.column_stack([result.series[name] for name in names])
    np.savetxt(path, matrix, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    return path


def _json_ready(kpis: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float | None]]:
    """NaN becomes null so the JSON is valid."""
    return {
        name: {key: (None if math.isnan(value) else value) for key, value in values.items()}
        for name, values in kpis.items()
    }


def print_stderr(line: str) -> None:
    """Progress lines go to stderr so stdout carries only the result."""
    print(line, file=sys.stderr, flush=True)
