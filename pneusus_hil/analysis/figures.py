"""PNG figures of a comparison, one per quantity, corresponding to the paper's Figs. 3-9.

All controllers are overlaid in each figure. Drawing uses matplotlib's object API on an Agg
canvas (no pyplot, no display, no global backend switch). A run that diverges would squash the
others into a flat line: when the peaks |value| of the runs, sorted, jump by more than a factor
of 100, the runs above the jump are drawn clipped to the range of the others and marked
"(off scale)" in the legend. Non-finite samples are left out of the lines.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pneusus_hil.analysis.kpi import KpiSettings

Run = Mapping[str, np.ndarray]
_OFF_SCALE_GAP = 100.0
_DPI = 120
_MAXIMUM_BUCKETS = 1500


@dataclass(frozen=True)
class _Plot:
    """One figure: file name, column, axis label, title and extra decorations."""

    file_name: str
    column: str
    label: str
    title: str
    decorate: Callable[[Axes, np.ndarray, Mapping[str, Run], KpiSettings], None] | None = None
    """Draws reference lines (funnel, limits) on the axes before the runs."""


def _funnel(time_s: np.ndarray, settings: KpiSettings) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower funnel edges kappa_upper rho(t) and -kappa_lower rho(t) in m."""
    funnel = settings.performance
    rho = np.array([funnel.rho_m(float(t)) for t in time_s])
    return funnel.kappa_upper * rho, -funnel.kappa_lower * rho


def _reference_time(runs: Mapping[str, Run]) -> np.ndarray:
    """The longest time axis among the runs, in s."""
    return max((np.asarray(run["time_s"], dtype=float) for run in runs.values()), key=len)


def _desired_trajectory(runs: Mapping[str, Run], time_s: np.ndarray) -> np.ndarray:
    """x_d = x1 - e1 in m, from a finite run as long as ``time_s`` (0 if there is none)."""
    for run in runs.values():
        if "tracking_error_m" in run and len(run["time_s"]) == len(time_s):
            desired = np.asarray(run["body_height_m"]) - np.asarray(run["tracking_error_m"])
            if np.all(np.isfinite(desired)):
                return desired
    return np.zeros_like(time_s)


def _decorate_displacement(
    ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings
) -> None:
    upper, lower = _funnel(t, s)
    desired = _desired_trajectory(runs, t)
    ax.plot(t, desired + upper, "k--", linewidth=1.0, label="PPF bounds")
    ax.plot(t, desired + lower, "k--", linewidth=1.0)


def _decorate_error(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
    upper, lower = _funnel(t, s)
    ax.plot(t, upper, "k--", linewidth=1.0, label="PPF bounds")
    ax.plot(t, lower, "k--", linewidth=1.0)
    rho_inf = s.performance.rho_inf_m
    ax.axhline(rho_inf, color="0.4", linestyle=":", linewidth=1.0, label="±rho_inf")
    ax.axhline(-rho_inf, color="0.4", linestyle=":", linewidth=1.0)


Decoration = Callable[[Axes, np.ndarray, Mapping[str, Run], KpiSettings], None]


def _limit_lines(value: float, label: str) -> Decoration:
    """Dashed horizontal lines at +-``value``."""

    def decorate(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
        ax.axhline(value, color="k", linestyle="--", linewidth=1.0, label=label)
        ax.axhline(-value, color="k", linestyle="--", linewidth=1.0)

    return decorate


def _decorate_voltage(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
    _limit_lines(s.saturation_bound_v, "±u_B")(ax, t, runs, s)


PLOTS: tuple[_Plot, ...] = (
    _Plot(
        "fig3_body_displacement.png",
        "body_height_m",
        "body displacement z_s (m)",
        "Sprung mass displacement (paper Fig. 3)",
        _decorate_displacement,
    ),
    _Plot(
        "fig4_tracking_error.png",
        "tracking_error_m",
        "tracking error e1 = x1 - x_d (m)",
        "Displacement tracking error (paper Fig. 4)",
        _decorate_error,
    ),
    _Plot(
        "fig5_body_acceleration.png",
        "body_acceleration_m_s2",
        "body acceleration (m/s²)",
        "Sprung mass acceleration (paper Fig. 5)",
    ),
    _Plot(
        "fig6_relative_suspension_deflection.png",
        "relative_suspension_deflection",
        "RSD = (z_s - z_u) / z_R (-)",
        "Relative suspension deflection (paper Fig. 6)",
        _limit_lines(1.0, "|RSD| = 1"),
    ),
    _Plot(
        "fig7_relative_tire_force.png",
        "relative_tire_force",
        "RTF = F_t / ((m_s + m_u) g) (-)",
        "Relative tire force (paper Fig. 7)",
        _limit_lines(1.0, "|RTF| = 1"),
    ),
    _Plot(
        "fig8_valve_voltage.png",
        "valve_voltage_v",
        "valve command u (V)",
        "Control signals (paper Fig. 8)",
        _decorate_voltage,
    ),
    _Plot(
        "fig9a_nussbaum_zeta.png",
        "nussbaum_zeta",
        "Nussbaum argument zeta (-)",
        "Nussbaum argument zeta (paper Fig. 9)",
    ),
    _Plot(
        "fig9b_nussbaum_gain.png",
        "nussbaum_gain",
        "Nussbaum gain N(zeta) (-)",
        "Nussbaum gain N(zeta) (paper Fig. 9)",
    ),
)
"""The figures in the order written; those of the Nussbaum signals only when a run has them."""


def write_figures(runs: Mapping[str, Run], settings: KpiSettings, out_dir: Path,
                  figure_format: str = "png") -> list[Path]:
    """Write one PNG per quantity into ``out_dir`` (created if needed); return their paths.

    ``runs`` maps a controller name to its series (columns as in
    :data:`pneusus_hil.analysis.kpi.SERIES_COLUMNS`, plus ``nussbaum_zeta`` and
    ``nussbaum_gain`` for controllers that have a Nussbaum gain).
    """
    if not runs:
        raise ValueError("there is no run to draw")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    time_s = _reference_time(runs)
    written = []
    for plot in PLOTS:
        having = {name: run for name, run in runs.items() if plot.column in run}
        if not having:
            continue
        path = out_dir / Path(plot.file_name).with_suffix(f".{figure_format}")
        _draw(plot, having, runs, time_s, settings, path)
        written.append(path)
    return written


def _draw(
    plot: _Plot,
    having: Mapping[str, Run],
    runs: Mapping[str, Run],
    time_s: np.ndarray,
    settings: KpiSettings,
    path: Path,
) -> None:
    figure = Figure(figsize=(9.0, 4.5), dpi=_DPI)
    figure.subplots_adjust(left=0.11, right=0.76, bottom=0.11, top=0.93)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    decorated_low, decorated_high = np.inf, -np.inf
    if plot.decorate is not None:
        plot.decorate(ax, time_s, runs, settings)
        decorated_low, decorated_high = float(ax.dataLim.y0), float(ax.dataLim.y1)
    off_scale_runs = _off_scale({name: _peak(run[plot.column]) for name, run in having.items()})
    low, high = decorated_low, decorated_high
    for name, run in having.items():
        values = np.asarray(run[plot.column], dtype=float)
        times = np.asarray(run["time_s"], dtype=float)
        finite = np.isfinite(values) & np.isfinite(times)
        off_scale = name in off_scale_runs
        ax.plot(
            *_envelope(times[finite], values[finite]),
            linewidth=1.0,
            label=f"{name} (off scale)" if off_scale else name,
        )
        if not off_scale and np.any(finite):
            low = min(low, float(np.min(values[finite])))
            high = max(high, float(np.max(values[finite])))
    if np.isfinite(low) and np.isfinite(high):
        span = high - low if high > low else max(abs(high), 1.0)
        ax.set_ylim(low - 0.05 * span, high + 0.05 * span)
    ax.set_xlim(float(time_s[0]), float(time_s[-1]))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(plot.label)
    ax.set_title(plot.title)
    ax.grid(True, linewidth=0.5, alpha=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    figure.savefig(path)


def _envelope(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At most about 2 * _MAXIMUM_BUCKETS points keeping each bucket's minimum and maximum.

    A 10 s run at 1 kHz has ten samples per pixel of the figure; drawing the per-bucket extremes
    in time order looks the same, keeps every peak, and is several times faster.
    """
    size = values.size // _MAXIMUM_BUCKETS
    if size < 3:
        return times, values
    count = values.size // size
    blocks = values[: count * size].reshape(count, size)
    lowest = np.argmin(blocks, axis=1)
    highest = np.argmax(blocks, axis=1)
    offsets = np.arange(count) * size
    picked = np.sort(np.concatenate([offsets + lowest, offsets + highest]))
    picked = np.concatenate([[0], picked, np.arange(count * size, values.size), [values.size - 1]])
    picked = np.unique(picked)
    return times[picked], values[picked]


def _off_scale(peaks: Mapping[str, float]) -> set[str]:
    """Runs whose peak lies above the first gap of more than _OFF_SCALE_GAP between sorted peaks."""
    ordered = sorted((peak, name) for name, peak in peaks.items() if peak > 0.0)
    for index in range(1, len(ordered)):
        if ordered[index][0] > _OFF_SCALE_GAP * ordered[index - 1][0]:
            return {name for _, name in ordered[index:]}
    return set()


def _peak(values: np.ndarray) -> float:
    """Largest finite |value|, NaN when there is none; +inf if the run has an infinity."""
    array = np.asarray(values, dtype=float)
    if np.any(np.isinf(array)):
        return float("inf")
    finite = array[np.isfinite(array)]
    return float(np.max(np.abs(finite))) if finite.size else float("nan")
