"""Suite outputs: JSON, CSV (one row per road x controller x rate), Markdown summary, heat map.

Every function takes the flat rows of :func:`pneusus_hil.suite.runner.suite_rows`. A road
"counts against" a controller when it diverged there, or when its Wk is above passive's;
"RSD > 1" is ``max_abs_rsd_after_skip`` > 1 (the suspension used more than its rattle space
after the first 0.1 s). Rows run through the daemon's measurement path are their own columns,
labelled ``<controller> (sensor)`` next to the full-state column; the summary then also
compares the two (Wk of the sensor path against full state, the velocity-estimation errors).

With ``--bound`` the rows also hold the comfort bound (controller ``"bound"``) and every row's
``share_of_achievable`` = (Wk_passive - Wk) / (Wk_passive - Wk_bound); the summary then has a
table of it and the heat map can show it instead of the change against passive. The bound is
never counted as a controller in the wins and losses.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
from pneusus_hil.sim.hil_reference import ESTIMATION_ERROR_KPIS
from pneusus_hil.suite.bound_jobs import BOUND_CONTROLLER, SHARE_COLUMN
from pneusus_hil.suite.runner import REFERENCE_CONTROLLER, SENSOR_PATH

Row = Mapping[str, Any]
RSD_KPI = "max_abs_rsd_after_skip"
_IDENTITY_COLUMNS = (
    "case", "group", "rate_hz", "controller", "measurement_path", "wk_change_vs_passive",
    "wk_change_vs_full_state", "funnel_replans", "diverged", "divergence_reason", "wall_time_s",
)
SENSOR_LABEL = " (sensor)"
"""Appended to a controller's name for its sensor-path runs in the summary and the heat map."""
_COLOUR_LIMIT = 1.0
"""The heat map's colour saturates at +-100 % Wk change (the cell text shows the value)."""


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(rows: Sequence[Row], path: Path, metadata: Mapping[str, Any]) -> Path:
    """``{"metadata": {...}, "kpi_descriptions": {...}, "rows": [...]}``; NaN is null."""
    document = {
        "metadata": dict(metadata),
        "kpi_descriptions": KPI_DESCRIPTIONS,
        "rows": [{key: _json_value(value) for key, value in row.items()} for row in rows],
    }
    path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n")
    return path


def csv_columns(rows: Sequence[Row]) -> list[str]:
    """Identity columns first (those the rows have), then every KPI in the order the rows
    first name them."""
    present = {key for row in rows for key in row}
    columns = [name for name in _IDENTITY_COLUMNS if name in present or not rows]
    for row in rows:
        columns.extend(key for key in row if key not in columns)
    return columns


def write_csv(rows: Sequence[Row], path: Path) -> Path:
    """One row per road x controller x rate; NaN is an empty cell."""
    columns = csv_columns(rows)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: _csv_value(row.get(key, "")) for key in columns})
    return path


def _csv_value(value: Any) -> Any:
    return "" if isinstance(value, float) and not math.isfinite(value) else value


def _percent(value: float) -> str:
    """``value`` (a fraction) in whole per cent; below 0.5 % in tenths, so that a change that
    rounds to zero keeps its sign (-0.13 % is "-0.1 %", not "+0 %", which read as no better
    than passive). Exactly 0 is "+0 %"."""
    if not _finite(value):
        return "-"
    percent = 100.0 * value
    rounded = round(percent) + 0  # + 0 turns -0 into 0
    if rounded == 0 and percent != 0.0:
        return f"{percent:+.1f} %"
    return f"{rounded:+d} %"


def _ordered(values: Sequence[Any]) -> list[Any]:
    return list(dict.fromkeys(values))


def _select(rows: Sequence[Row], **match: Any) -> list[Row]:
    return [row for row in rows if all(row[key] == value for key, value in match.items())]


def label(row: Row) -> str:
    """The column a row belongs to: the controller, with :data:`SENSOR_LABEL` for a
    sensor-path run."""
    sensor = row.get("measurement_path") == SENSOR_PATH
    return f"{row['controller']}{SENSOR_LABEL if sensor else ''}"


def _labelled(rows: Sequence[Row]) -> list[dict[str, Any]]:
    return [{**row, "label": label(row)} for row in rows]


def markdown_summary(rows: Sequence[Row], title: str, wall_time_s: float | None = None) -> str:
    """Per rate: Wk change per road group and controller (mean [min, max] over the roads that
    did not diverge), divergence, RSD > 1 and re-plan counts, and one wins/losses line per
    controller; with sensor-path rows also the sensor path against full state."""
    rows = _labelled(rows)
    lines = [f"# {title}", ""]
    controllers = _ordered([row["label"] for row in rows])
    sensor = any(row.get("measurement_path") == SENSOR_PATH for row in rows)
    if wall_time_s is not None:
        lines += [f"{len(rows)} runs, wall time {wall_time_s:.1f} s.", ""]
    lines += [
        "Wk change = ISO 2631-1 Wk weighted RMS body acceleration / passive's on the same road "
        "and rate - 1 (negative is better). Cells: mean over the group's roads that did not "
        "diverge, [min, max]. A diverged run's KPIs cover only the time before it diverged.",
        "",
    ]
    if sensor:
        lines += [
            f"`<controller>{SENSOR_LABEL}`: the same controller through the daemon's measurement "
            "and command paths (heights and pressure quantised as on the wire, the model-based "
            "estimator, the nominal mass, the safety gate) instead of the true states.",
            "",
        ]
    for rate in _ordered([row["rate_hz"] for row in rows]):
        at_rate = _select(rows, rate_hz=rate)
        groups = _ordered([row["group"] for row in at_rate])
        lines += [f"## {rate:g} Hz", "", "### Wk change against passive", ""]
        lines += _table_header(controllers)
        for group in groups:
            cells = [_group_cell(_select(at_rate, group=group, label=c)) for c in controllers]
            count = len(_select(at_rate, group=group, label=controllers[0]))
            lines.append(f"| {group} ({count}) | " + " | ".join(cells) + " |")
        lines += ["", "### Divergences / max|RSD| > 1 / funnel re-plans (runs, runs, total)", ""]
        lines += _table_header(controllers)
        for group in groups:
            cells = [_count_cell(_select(at_rate, group=group, label=c)) for c in controllers]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
        if any(_finite(row.get(SHARE_COLUMN)) for row in at_rate):
            lines += _share_section(at_rate, groups, controllers)
        if sensor:
            lines += _sensor_tables(at_rate, groups)
        lines += ["", "### Wins and losses against passive", ""]
        lines += [_wins_line(at_rate, name) for name in controllers
                  if name not in (REFERENCE_CONTROLLER, BOUND_CONTROLLER)]
        lines.append("")
    lines += [
        "Re-plans: `-` means the KPIs do not report `funnel_replans` (controllers without a "
        "re-planning funnel, or a KPI set that predates it).",
        "",
    ]
    return "\n".join(lines)


def _share_section(rows: Sequence[Row], groups: Sequence[str],
                   controllers: Sequence[str]) -> list[str]:
    """Share of the achievable improvement per group and controller, and failed bounds."""
    shown = [name for name in controllers if name not in (REFERENCE_CONTROLLER,
                                                          BOUND_CONTROLLER)]
    lines = ["", "### Share of the achievable improvement", "",
             "(Wk_passive - Wk) / (Wk_passive - Wk_bound) on the same road and rate: 0 % is "
             "passive, 100 % the comfort bound (the best ride found with full preview, a local "
             "optimum, not a proof); mean [min, max] over the roads that did not diverge.", ""]
    lines += _table_header(shown)
    for group in groups:
        cells = [_group_cell(_select(rows, group=group, controller=c), SHARE_COLUMN)
                 for c in shown]
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    failed = [row for row in _select(rows, controller=BOUND_CONTROLLER)
              if not _finite(row.get("rms_acceleration_iso_wk_m_s2"))]
    kept = [row for row in _select(rows, controller=BOUND_CONTROLLER)
            if row.get("bound_improved") == 0.0 and row not in failed]
    for row in failed:
        lines.append(f"- no bound on {row['case']}: {row.get('bound_note', '')}")
    for row in kept:
        lines.append(f"- {row['case']}: {row.get('bound_note', '')}")
    return lines


def _sensor_tables(rows: Sequence[Row], groups: Sequence[str]) -> list[str]:
    """Sensor path against full state per group and controller: the Wk change, and the RMS
    velocity-estimation errors (body / wheel, mean [max] over the group's roads)."""
    sensor_rows = [row for row in rows if row.get("measurement_path") == SENSOR_PATH]
    names = _ordered([row["controller"] for row in sensor_rows])
    lines = ["", "### Sensor path against full state: Wk_sensor / Wk_full - 1", ""]
    lines += _table_header(names)
    for group in groups:
        cells = [_group_cell(_select(sensor_rows, group=group, controller=name),
                             "wk_change_vs_full_state") for name in names]
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    lines += ["", "### RMS velocity-estimation error / RMS velocity, body / wheel: mean [max]",
              ""]
    lines += _table_header(names)
    body = ESTIMATION_ERROR_KPIS["body_velocity_m_s"]
    wheel = ESTIMATION_ERROR_KPIS["wheel_velocity_m_s"]
    for group in groups:
        cells = []
        for name in names:
            selected = _select(sensor_rows, group=group, controller=name)
            cells.append(f"{_mean_max(selected, body)} / {_mean_max(selected, wheel)}")
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    return lines


def _mean_max(rows: Sequence[Row], key: str) -> str:
    values = [row[key] for row in rows if not row["diverged"] and _finite(row.get(key))]
    if not values:
        return "-"
    return f"{100.0 * float(np.mean(values)):.1f} % [{100.0 * max(values):.1f} %]"


def _table_header(controllers: Sequence[str]) -> list[str]:
    return ["| group (roads) | " + " | ".join(controllers) + " |",
            "|---|" + "---:|" * len(controllers)]


def _group_cell(rows: Sequence[Row], key: str = "wk_change_vs_passive") -> str:
    values = [row[key] for row in rows if not row["diverged"] and _finite(row.get(key))]
    if not values:
        return "-"
    if len(values) == 1:
        return _percent(values[0])
    return f"{_percent(float(np.mean(values)))} [{_percent(min(values))}, {_percent(max(values))}]"


def _count_cell(rows: Sequence[Row]) -> str:
    diverged = sum(1 for row in rows if row["diverged"])
    rsd = sum(1 for row in rows if _finite(row.get(RSD_KPI)) and row[RSD_KPI] > 1.0)
    replans = [row["funnel_replans"] for row in rows if _finite(row["funnel_replans"])]
    replan_text = f"{sum(replans):g}" if replans else "-"
    return f"{diverged} / {rsd} / {replan_text}"


def _wins_line(rows: Sequence[Row], name: str) -> str:
    own = _select(rows, label=name)
    wins = [row for row in own if not row["diverged"] and _finite(row["wk_change_vs_passive"])
            and row["wk_change_vs_passive"] < 0.0]
    diverged = [row for row in own if row["diverged"]]
    losses = [row for row in own if row not in wins]
    best = 0
    for case in _ordered([row["case"] for row in own]):
        candidates = [row for row in _select(rows, case=case)
                      if not row["diverged"] and _finite(row["wk_change_vs_passive"])
                      and row["controller"] != BOUND_CONTROLLER]
        if candidates and min(candidates, key=lambda r: r["wk_change_vs_passive"]) in own:
            best += 1
    worst = max((row for row in own if not row["diverged"]
                 and _finite(row["wk_change_vs_passive"])),
                key=lambda r: r["wk_change_vs_passive"], default=None)
    worst_text = (f"; worst {_percent(worst['wk_change_vs_passive'])} on {worst['case']}"
                  if worst is not None else "")
    return (f"- **{name}**: better than passive on {len(wins)}/{len(own)} roads, worse or "
            f"diverged on {len(losses)} ({len(diverged)} diverged); best of all on {best}"
            f"{worst_text}.")


HEATMAP_METRICS: dict[str, tuple[str, str, str]] = {
    "change": ("wk_change_vs_passive", "Wk change against passive", "Wk / Wk_passive - 1"),
    "share": (SHARE_COLUMN, "share of the achievable improvement",
              "(Wk_passive - Wk) /\n(Wk_passive - Wk_bound)"),
}
"""Heat-map metrics: name -> (row key, title, colour-bar label)."""


def write_heatmap(rows: Sequence[Row], rate_hz: float, path: Path, title: str,
                  metric: str = "change") -> Path:
    """Roads (rows) x controllers (columns); colour = Wk change vs passive (``metric``
    "change") or the share of the achievable improvement ("share", needs the bound rows) on a
    diverging map centred on 0 (clipped at +-100 %, the text gives the value; for the share
    blue is good, as for the change); diverged runs are grey with "DIV", a black triangle
    marks max|RSD| > 1, a ring marks funnel re-plans and black lines separate the road
    groups."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    key, metric_title, colour_label = HEATMAP_METRICS[metric]
    at_rate = _select(_labelled(rows), rate_hz=rate_hz)
    cases = _ordered([row["case"] for row in at_rate])
    controllers = _ordered([row["label"] for row in at_rate])
    index = {(row["case"], row["label"]): row for row in at_rate}
    values = np.full((len(cases), len(controllers)), np.nan)
    for i, case in enumerate(cases):
        for j, name in enumerate(controllers):
            row = index.get((case, name))
            if row is not None and not row["diverged"] and _finite(row.get(key)):
                values[i, j] = row[key]
    figure = Figure(figsize=(2.6 + 1.05 * len(controllers), 1.6 + 0.24 * len(cases)), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot(1, 1, 1)
    axes.set_facecolor("0.75")
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-_COLOUR_LIMIT, vmax=_COLOUR_LIMIT)
    image = axes.imshow(np.clip(values, -_COLOUR_LIMIT, _COLOUR_LIMIT),
                        cmap="RdBu_r" if metric == "change" else "RdBu", norm=norm,
                        aspect="auto", interpolation="nearest")
    for i, case in enumerate(cases):
        for j, name in enumerate(controllers):
            row = index.get((case, name))
            if row is None:
                continue
            if row["diverged"]:
                label, colour = "DIV", "black"
            else:
                value = values[i, j]
                label = _percent(value).replace(" ", "")
                colour = "white" if _finite(value) and abs(value) > 0.6 else "black"
            axes.text(j, i, label, ha="center", va="center", fontsize=7, color=colour)
            if _finite(row.get(RSD_KPI)) and row[RSD_KPI] > 1.0:
                axes.plot(j + 0.36, i - 0.2, marker="^", markersize=4, color="black")
            if _finite(row["funnel_replans"]) and row["funnel_replans"] > 0:
                axes.plot(j - 0.36, i - 0.2, marker="o", markersize=4, markerfacecolor="none",
                          markeredgecolor="black")
    groups = [next(row["group"] for row in at_rate if row["case"] == case) for case in cases]
    for i in range(1, len(cases)):
        if groups[i] != groups[i - 1]:
            axes.axhline(i - 0.5, color="black", linewidth=0.8)
    axes.set_xticks(range(len(controllers)), controllers, rotation=30, ha="right", fontsize=8)
    axes.set_yticks(range(len(cases)), cases, fontsize=7)
    axes.set_title(f"{title}: {metric_title}, {rate_hz:g} Hz", fontsize=10)
    colourbar = figure.colorbar(image, ax=axes, extend="max" if metric == "change" else "min",
                                fraction=0.04, pad=0.02)
    colourbar.set_label(colour_label, fontsize=8)
    colourbar.ax.tick_params(labelsize=7)
    legend = [
        Line2D([], [], marker="^", linestyle="", color="black", label="max|RSD| > 1"),
        Line2D([], [], marker="o", linestyle="", markerfacecolor="none", color="black",
               label="funnel re-plans > 0"),
        Line2D([], [], marker="s", linestyle="", color="0.75", label="DIV: diverged"),
    ]
    figure.legend(handles=legend, loc="lower center", ncol=3, fontsize=7, frameon=False)
    figure.tight_layout(rect=(0.0, 0.03, 1.0, 1.0))
    figure.savefig(path)
    return path
