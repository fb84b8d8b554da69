"""The sweep's Markdown summary and figures (matplotlib, Agg; no display needed).

* Run counts and the status of every run per controller (ok, diverged, error, lost).
* The distribution of the Wk change against passive per controller (and rate when there are
  several): count, mean, median, 5th/95th percentile, min, max and how many runs were better
  than passive; figure ``wk-change.png`` (box plot with every run as a dot).
* The worst runs per controller (largest Wk change) with their axis values.
* Divergences and errors, with the first error messages.
* ``wk-change-vs-<axis>.png`` for every numeric axis: the Wk change of every run against the
  axis value, one colour per controller.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pneusus_hil.sweep.engine import describe
from pneusus_hil.sweep.run import (
    STATUS_DIVERGED,
    STATUS_ERROR,
    STATUS_LOST,
    STATUS_OK,
    STATUS_PENDING,
)
from pneusus_hil.sweep.spec import REFERENCE_CONTROLLER
from pneusus_hil.sweep.table import WK_CHANGE, Row

WORST_RUNS = 3
ERRORS_LISTED = 10
MAXIMUM_AXIS_FIGURES = 8


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _percent(value: float) -> str:
    return f"{100.0 * value:+.1f} %" if _finite(value) else "-"


def _groups(rows: Sequence[Row]) -> dict[str, list[Row]]:
    """Rows by controller (``controller @ rate`` when there are several rates), passive out."""
    rates = {row["rate_hz"] for row in rows}
    groups: dict[str, list[Row]] = {}
    for row in rows:
        if row["controller"] == REFERENCE_CONTROLLER:
            continue
        name = row["controller"]
        if len(rates) > 1:
            name = f"{name} @ {row['rate_hz']:g} Hz"
        groups.setdefault(name, []).append(row)
    return groups


def _axis_names(rows: Sequence[Row]) -> list[str]:
    return [key for key in (rows[0] if rows else {}) if key.startswith("axis.")]


def markdown_summary(rows: Sequence[Row], title: str, facts: Sequence[str] = (),
                     figures: Sequence[Path] = ()) -> str:
    """The summary text (see the module docstring); ``facts`` are lines under the title."""
    lines = [f"# {title}", ""]
    lines += [f"- {fact}" for fact in facts]
    lines += ["", "## Runs by status", "",
              "| controller | runs | ok | diverged | error | lost | pending |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    by_controller: dict[str, list[Row]] = {}
    for row in rows:
        by_controller.setdefault(row["controller"], []).append(row)
    for name, own in by_controller.items():
        counts = [sum(1 for r in own if r["status"] == s)
                  for s in (STATUS_OK, STATUS_DIVERGED, STATUS_ERROR, STATUS_LOST,
                            STATUS_PENDING)]
        lines.append(f"| {name} | {len(own)} | " + " | ".join(map(str, counts)) + " |")
    lines += ["", "## Wk change against passive", "",
              "Wk change = ISO 2631-1 Wk weighted RMS body acceleration / passive's on the same "
              "resolved scenario and rate - 1 (negative is better), over the runs where both "
              "finished without diverging.", "",
              "| controller | runs | mean | median | p5 | p95 | min | max | better than passive |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    groups = _groups(rows)
    for name, own in groups.items():
        values = np.array([r[WK_CHANGE] for r in own if _finite(r[WK_CHANGE])])
        if values.size == 0:
            lines.append(f"| {name} | 0 | - | - | - | - | - | - | - |")
            continue
        better = int(np.sum(values < 0.0))
        cells = [np.mean(values), np.median(values), np.percentile(values, 5),
                 np.percentile(values, 95), np.min(values), np.max(values)]
        lines.append(f"| {name} | {values.size} | " + " | ".join(_percent(float(c)) for c in cells)
                     + f" | {better}/{values.size} |")
    axes = _axis_names(rows)
    lines += ["", f"## Worst runs per controller (largest Wk change, up to {WORST_RUNS})", ""]
    header = ["controller", "run", "Wk change", *(a.removeprefix("axis.") for a in axes)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, own in groups.items():
        ranked = sorted((r for r in own if _finite(r[WK_CHANGE])), key=lambda r: -r[WK_CHANGE])
        for row in ranked[:WORST_RUNS]:
            cells = [name, f"`{row['run']}`", _percent(row[WK_CHANGE]),
                     *(describe(row[a]) for a in axes)]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Failures and divergences", ""]
    failed = [r for r in rows if r["status"] in (STATUS_DIVERGED, STATUS_ERROR, STATUS_LOST)]
    if not failed:
        lines.append("None: every run finished without diverging.")
    else:
        lines += ["| controller | diverged | error | lost |", "|---|---:|---:|---:|"]
        for name, own in by_controller.items():
            counts = [sum(1 for r in own if r["status"] == s)
                      for s in (STATUS_DIVERGED, STATUS_ERROR, STATUS_LOST)]
            if any(counts):
                lines.append(f"| {name} | " + " | ".join(map(str, counts)) + " |")
        diverged = [r for r in rows if r["status"] == STATUS_DIVERGED]
        if diverged:
            shown = min(len(diverged), ERRORS_LISTED)
            lines += ["", f"Diverged ({len(diverged)}; first {shown}):", ""]
            lines += [f"- `{r['run']}` at {r.get('divergence_time_s', math.nan):.3f} s: "
                      f"{r['divergence_reason']}" for r in diverged[:ERRORS_LISTED]]
        errors = [r for r in rows if r["status"] in (STATUS_ERROR, STATUS_LOST)]
        if errors:
            shown = min(len(errors), ERRORS_LISTED)
            lines += ["", f"Errors ({len(errors)}; first {shown}):", ""]
            lines += [f"- `{r['run']}` ({r['status']}): {r['error']}"
                      for r in errors[:ERRORS_LISTED]]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{path.stem}]({path.name})" for path in figures]
    lines.append("")
    return "\n".join(lines)


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(figure)
    return figure


def write_distribution_figure(rows: Sequence[Row], path: Path, title: str) -> Path | None:
    """Box plot of the Wk change per controller with every run as a dot; None when no run
    has a Wk change."""
    groups = _groups(rows)
    data = {name: [100.0 * r[WK_CHANGE] for r in own if _finite(r[WK_CHANGE])]
            for name, own in groups.items()}
    data = {name: values for name, values in data.items() if values}
    if not data:
        return None
    figure = _figure(1.8 + 1.2 * len(data), 4.2)
    axes = figure.add_subplot(1, 1, 1)
    names = list(data)
    axes.boxplot([data[n] for n in names], showfliers=False)
    generator = np.random.default_rng(0)
    for index, name in enumerate(names, start=1):
        values = data[name]
        axes.plot(index + generator.uniform(-0.18, 0.18, len(values)), values, ".",
                  markersize=3, alpha=0.6, color="tab:blue")
    labels = []
    for name in names:
        own = groups[name]
        failed = sum(1 for r in own if r["status"] != STATUS_OK)
        labels.append(f"{name}\n{len(data[name])} runs" + (f", {failed} failed" if failed else ""))
    axes.set_xticks(range(1, len(names) + 1), labels, fontsize=8)
    axes.axhline(0.0, color="black", linewidth=0.8)
    axes.set_ylabel("Wk change against passive (%)")
    axes.set_title(title, fontsize=10)
    axes.grid(axis="y", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path)
    return path


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-")


def write_axis_figures(rows: Sequence[Row], directory: Path, title: str) -> list[Path]:
    """One scatter of Wk change against each numeric axis (up to
    :data:`MAXIMUM_AXIS_FIGURES`)."""
    groups = _groups(rows)
    written: list[Path] = []
    for axis in _axis_names(rows)[:MAXIMUM_AXIS_FIGURES]:
        if not all(_finite(row[axis]) for row in rows):
            continue
        figure = _figure(6.0, 4.0)
        axes = figure.add_subplot(1, 1, 1)
        plotted = False
        for name, own in groups.items():
            points = [(r[axis], 100.0 * r[WK_CHANGE]) for r in own if _finite(r[WK_CHANGE])]
            if points:
                x, y = zip(*points, strict=True)
                axes.plot(x, y, "o", markersize=3.5, alpha=0.7, label=name)
                plotted = True
        if not plotted:
            continue
        axes.axhline(0.0, color="black", linewidth=0.8)
        axes.set_xlabel(axis.removeprefix("axis."))
        axes.set_ylabel("Wk change against passive (%)")
        axes.set_title(title, fontsize=10)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=7)
        figure.tight_layout()
        path = directory / f"wk-change-vs-{_slug(axis.removeprefix('axis.'))}.png"
        figure.savefig(path)
        written.append(path)
    return written


def write_summary(rows: Sequence[Row], directory: Path, title: str,
                  facts: Sequence[str] = ()) -> tuple[Path, list[Path]]:
    """Figures and ``summary.md`` in ``directory``; returns (summary, figures)."""
    figures: list[Path] = []
    distribution = write_distribution_figure(rows, directory / "wk-change.png", title)
    if distribution is not None:
        figures.append(distribution)
    figures.extend(write_axis_figures(rows, directory, title))
    summary = directory / "summary.md"
    summary.write_text(markdown_summary(rows, title, facts, figures))
    return summary, figures


def facts_line(counts: Mapping[str, int]) -> str:
    """``ok 190, diverged 8, error 2``."""
    return ", ".join(f"{status} {count}" for status, count in counts.items())
