"""Run several controllers on one scenario and tabulate their KPIs (the paper's comparison).

Outputs are written atomically (:mod:`pneusus_hil.files`): a CSV through a temporary file, the
comparison's set of files through a staging directory, so a failure (a full disk) leaves no
half-written file and none of the set.
"""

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
from pneusus_hil.files import atomic_file, final_paths, staged_directory, write_text_atomically
from pneusus_hil.sim.closed_loop import (
    MeasurementPath,
    RunResult,
    check_duration,
    run_closed_loop,
)
from pneusus_hil.sim.memory import check_memory, count_signal_columns, estimate_memory, run_rows
from pneusus_hil.sim.scenario import Scenario

_CSV_ROWS_PER_BLOCK = 65536
"""Rows formatted at a time when a CSV is written (the whole table is never copied at once)."""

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
    """Simulate every controller in ``controllers`` and compute its KPIs.

    The runs are checked together first (:func:`check_comparison`): a comparison whose runs
    would not fit in memory side by side is refused before the first one starts.
    """
    check_comparison(scenario, controllers, rate_hz, duration_s)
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


def check_comparison(
    scenario: Scenario,
    controllers: Sequence[str],
    rate_hz: float,
    duration_s: float | None = None,
    figures: bool = False,
) -> None:
    """Raise (one line) when the runs of a comparison are too short
    (:func:`~pneusus_hil.sim.closed_loop.check_duration`) or, kept side by side (and drawn,
    with ``figures``), would not fit in memory (:mod:`pneusus_hil.sim.memory`)."""
    length_s = scenario.duration_s if duration_s is None else duration_s
    check_duration(length_s, rate_hz)
    signals = [count_signal_columns(make_controller(name, scenario.controller, rate_hz))
               for name in controllers]
    what = (f"the run of {controllers[0]}" if len(controllers) == 1
            else f"the comparison of {len(controllers)} controllers")
    check_memory(estimate_memory(run_rows(length_s, rate_hz), signals, figures),
                 f"{what} ({length_s:g} s at {rate_hz:g} Hz)")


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


def write_comparison(comparison: Comparison, out_dir: Path, settings: KpiSettings,
                     figure_format: str = "png") -> list[Path]:
    """Write kpis.md, kpis.json and the figures (``figure_format``: png, svg or pdf), all or
    none (a staging directory inside ``out_dir``); return the paths written."""
    from pneusus_hil.analysis.figures import write_figures

    header = f"KPIs, scenario `{comparison.scenario}`, control rate {comparison.rate_hz:g} Hz\n\n"
    legend = "\n".join(f"- `{key}`: {KPI_DESCRIPTIONS[key]}" for key in TABLE_KPIS)
    with staged_directory(out_dir) as staging:
        markdown_path = staging / "kpis.md"
        markdown_path.write_text(header + markdown_table(comparison.kpis) + "\n\n" + legend + "\n")
        json_path = staging / "kpis.json"
        json_path.write_text(
            json.dumps(_json_ready(comparison.kpis), indent=2, allow_nan=False) + "\n")
        figures = write_figures({n: r.series for n, r in comparison.runs.items()}, settings,
                                staging, figure_format=figure_format)
        written = [markdown_path, json_path, *figures]
    return final_paths(written, staging, out_dir)


def write_series_csv(result: RunResult, path: Path) -> Path:
    """Write every recorded series of a run as CSV with a header row (SI units in the names),
    atomically (a temporary file renamed onto ``path``), a block of rows at a time."""
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.series)
    columns = [np.asarray(result.series[name]) for name in names]
    rows = len(columns[0]) if columns else 0
    with atomic_file(path) as temporary, temporary.open("w", encoding="utf-8") as handle:
        handle.write(",".join(names) + "\n")
        for start in range(0, rows, _CSV_ROWS_PER_BLOCK):
            block = np.column_stack([column[start:start + _CSV_ROWS_PER_BLOCK]
                                     for column in columns])
            np.savetxt(handle, block, delimiter=",", fmt="%.9g")
    return path


def write_kpis_json(kpis: Mapping[str, float], path: Path) -> Path:
    """Write one run's KPIs as JSON (NaN as null), atomically."""
    document = {key: (None if math.isnan(value) else value) for key, value in kpis.items()}
    return write_text_atomically(path, json.dumps(document, indent=2) + "\n")


def _json_ready(kpis: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float | None]]:
    """NaN becomes null so the JSON is valid."""
    return {
        name: {key: (None if math.isnan(value) else value) for key, value in values.items()}
        for name, values in kpis.items()
    }


def print_stderr(line: str) -> None:
    """Progress lines go to stderr so stdout carries only the result."""
    print(line, file=sys.stderr, flush=True)
