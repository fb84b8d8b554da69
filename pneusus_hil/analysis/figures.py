"""Figures of a comparison, one per quantity, corresponding to the paper's Figs. 3-9.

Made to be printed: every controller has its own colour, line style and marker
(:data:`CONTROLLER_STYLES`, chosen so that the lines stay apart in greyscale too), a display
name in the legend (``CFC``, ``Sky-hook``) and the axes use mathtext (:math:`z_s`,
:math:`\\zeta`). Files are PNG (200 dpi), SVG or PDF (``figure_format``).

Where one run sets the scale so that the others overlap (passive at ±6 cm against the active
controllers' ±1 mm on the paper scenario), a second panel below shows the others from the time
the funnel has narrowed (:func:`steady_from_s`) on their own scale. Fig. 4 is not Fig. 3 again:
its top panel is e1 in the funnel during the transient, its bottom panel e1/ρ(t), which must
stay inside (−κ, κ̄) for the whole run. Fig. 8 is a small panel per controller for the first
second (saturation and chattering, one line each) above the steady state of all of them.

A run that diverges would squash the others into a flat line: when the peaks |value| of the
runs, sorted, jump by more than a factor of 100, the runs above the jump are drawn clipped to
the range of the others and marked "(off scale)" in the legend. Non-finite samples are left out
of the lines. Drawing uses matplotlib's object API on an Agg canvas (no pyplot, no display, no
global backend switch).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pneusus_hil.analysis.kpi import KpiSettings

Run = Mapping[str, np.ndarray]
FIGURE_FORMATS: tuple[str, ...] = ("png", "svg", "pdf")
_OFF_SCALE_GAP = 100.0
_ZOOM_GAP = 4.0
"""A second panel when the largest steady-state peak is this many times the others'."""
_DPI = 200
_MAXIMUM_BUCKETS = 1500
_MARKERS_PER_PANEL = 9
_FIRST_SECOND_S = 1.0
_WIDTH_IN = 9.0


@dataclass(frozen=True)
class LineStyle:
    """How one controller is drawn: legend name, colour, dash pattern, marker, width."""

    name: str
    color: str
    dashes: tuple[float, ...]
    """On/off lengths in points; () is a solid line."""
    marker: str
    width: float = 1.3


CONTROLLER_STYLES: dict[str, LineStyle] = {
    "passive": LineStyle("Passive", "#8c8c8c", (5.0, 1.5, 1.0, 1.5), "o", 1.2),
    "backstepping": LineStyle("Backstepping", "#E69F00", (6.0, 2.0), "s"),
    "cfc": LineStyle("CFC", "#56B4E9", (1.2, 1.3), "^", 1.6),
    "ppf": LineStyle("PPF", "#009E73", (8.0, 2.0, 1.5, 2.0, 1.5, 2.0), "D"),
    "proposed": LineStyle("Proposed", "#0b3a8c", (), "v", 1.7),
    "proposed_paper_literal": LineStyle("Proposed (paper-literal)", "#CC79A7", (3.0, 3.0), "X"),
    "skyhook": LineStyle("Sky-hook", "#8B4513", (10.0, 3.0), "P"),
    "lqr": LineStyle("LQR", "#000000", (2.0, 2.0, 6.0, 2.0), "*"),
    "proposed_road": LineStyle("Proposed (road)", "#D55E00", (), "h", 1.2),
    "bound": LineStyle("Comfort bound", "#404040", (1.0, 1.0), "+", 1.2),
    "hil": LineStyle("HIL run", "#0b3a8c", (), "v", 1.7),
}
"""Okabe-Ito colours of different lightness, a dash pattern and a marker per controller."""
_FALLBACK_STYLES = (
    LineStyle("", "#117733", (4.0, 1.0), "<"),
    LineStyle("", "#882255", (1.0, 3.0), ">"),
    LineStyle("", "#44AA99", (7.0, 1.0, 1.0, 1.0), "1"),
)


def style_of(name: str, position: int = 0) -> LineStyle:
    """The line style of controller ``name`` (one of a few spares for unknown names)."""
    if name in CONTROLLER_STYLES:
        return CONTROLLER_STYLES[name]
    spare = _FALLBACK_STYLES[position % len(_FALLBACK_STYLES)]
    return LineStyle(name.replace("_", " "), spare.color, spare.dashes, spare.marker)


def display_name(name: str) -> str:
    """The legend name of controller ``name``."""
    return style_of(name).name


@dataclass(frozen=True)
class _Plot:
    """One figure: file stem, column, axis label, title and its layout."""

    stem: str
    column: str
    label: str
    title: str
    decorate: Callable[[Axes, np.ndarray, Mapping[str, Run], KpiSettings], None] | None = None
    """Draws reference lines (funnel, limits) on an axes before the runs."""
    layout: str = "zoom"
    """``zoom`` (a second panel when one run sets the scale), ``funnel`` (Fig. 4) or
    ``valve`` (Fig. 8)."""

    @property
    def file_name(self) -> str:
        """The PNG's name (other formats change the suffix)."""
        return f"{self.stem}.png"


def _funnel(time_s: np.ndarray, settings: KpiSettings) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower funnel edges kappa_upper rho(t) and -kappa_lower rho(t) in m."""
    funnel = settings.performance
    rho = np.array([funnel.rho_m(float(t)) for t in time_s])
    return funnel.kappa_upper * rho, -funnel.kappa_lower * rho


def steady_from_s(settings: KpiSettings, time_s: np.ndarray) -> float:
    """When the funnel has narrowed to twice rho_inf (1.96 s on the paper scenario), at most a
    third of the run: where the zoomed panels start."""
    funnel = settings.performance
    start, end = float(time_s[0]), float(time_s[-1])
    candidates = time_s[np.array([funnel.rho_m(float(t)) <= 2.0 * funnel.rho_inf_m
                                  for t in time_s])]
    limit = start + (end - start) / 3.0
    return min(float(candidates[0]) if candidates.size else limit, limit)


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


_REFERENCE = {"color": "k", "linewidth": 0.9}


def _decorate_displacement(
    ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings
) -> None:
    upper, lower = _funnel(t, s)
    desired = _desired_trajectory(runs, t)
    ax.plot(t, desired + upper, linestyle="--", label=r"PPF bounds $x_d + \bar\kappa\rho(t)$, "
            r"$x_d - \underline{\kappa}\rho(t)$", **_REFERENCE)
    ax.plot(t, desired + lower, linestyle="--", **_REFERENCE)


def _decorate_error(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
    upper, lower = _funnel(t, s)
    ax.plot(t, upper, linestyle="--", label=r"funnel $\bar\kappa\rho(t)$, "
            r"$-\underline{\kappa}\rho(t)$", **_REFERENCE)
    ax.plot(t, lower, linestyle="--", **_REFERENCE)
    rho_inf = s.performance.rho_inf_m
    ax.axhline(rho_inf, color="0.45", linestyle=":", linewidth=1.0, label=r"$\pm\rho_\infty$")
    ax.axhline(-rho_inf, color="0.45", linestyle=":", linewidth=1.0)


Decoration = Callable[[Axes, np.ndarray, Mapping[str, Run], KpiSettings], None]


def _limit_lines(value: float, label: str) -> Decoration:
    """Dashed horizontal lines at +-``value``."""

    def decorate(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
        ax.axhline(value, linestyle="--", label=label, **_REFERENCE)
        ax.axhline(-value, linestyle="--", **_REFERENCE)

    return decorate


def _decorate_voltage(ax: Axes, t: np.ndarray, runs: Mapping[str, Run], s: KpiSettings) -> None:
    _limit_lines(s.saturation_bound_v, r"$\pm u_B$")(ax, t, runs, s)


PLOTS: tuple[_Plot, ...] = (
    _Plot("fig3_body_displacement", "body_height_m", r"body displacement $z_s$ (m)",
          "Sprung mass displacement (paper Fig. 3)", _decorate_displacement),
    _Plot("fig4_tracking_error", "tracking_error_m", r"tracking error $e_1 = x_1 - x_d$ (m)",
          "Displacement tracking error (paper Fig. 4)", _decorate_error, layout="funnel"),
    _Plot("fig5_body_acceleration", "body_acceleration_m_s2",
          r"body acceleration $\ddot z_s$ (m/s$^2$)", "Sprung mass acceleration (paper Fig. 5)"),
    _Plot("fig6_relative_suspension_deflection", "relative_suspension_deflection",
          r"RSD $= (z_s - z_u)/z_R$ (–)", "Relative suspension deflection (paper Fig. 6)",
          _limit_lines(1.0, r"$|\mathrm{RSD}| = 1$")),
    _Plot("fig7_relative_tire_force", "relative_tire_force",
          r"RTF $= F_t / ((m_s + m_u)\,g)$ (–)", "Relative tire force (paper Fig. 7)",
          _limit_lines(1.0, r"$|\mathrm{RTF}| = 1$")),
    _Plot("fig8_valve_voltage", "valve_voltage_v", r"valve command $u$ (V)",
          "Control signals (paper Fig. 8)", _decorate_voltage, layout="valve"),
    _Plot("fig9a_nussbaum_zeta", "nussbaum_zeta", r"Nussbaum argument $\zeta$ (–)",
          r"Nussbaum argument $\zeta$ (paper Fig. 9)"),
    _Plot("fig9b_nussbaum_gain", "nussbaum_gain", r"Nussbaum gain $N(\zeta)$ (–)",
          r"Nussbaum gain $N(\zeta)$ (paper Fig. 9)"),
)
"""The figures in the order written; those of the Nussbaum signals only when a run has them."""


def write_figures(runs: Mapping[str, Run], settings: KpiSettings, out_dir: Path,
                  figure_format: str = "png") -> list[Path]:
    """Write one figure per quantity into ``out_dir`` (created if needed); return their paths.

    ``runs`` maps a controller name to its series (columns as in
    :data:`pneusus_hil.analysis.kpi.SERIES_COLUMNS`, plus ``nussbaum_zeta`` and
    ``nussbaum_gain`` for controllers that have a Nussbaum gain). ``figure_format``: png
    (200 dpi), svg or pdf.
    """
    if not runs:
        raise ValueError("there is no run to draw")
    if figure_format not in FIGURE_FORMATS:
        raise ValueError(f"figure format {figure_format!r}: allowed {', '.join(FIGURE_FORMATS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    time_s = _reference_time(runs)
    order = {name: position for position, name in enumerate(runs)}
    written = []
    for plot in PLOTS:
        having = {name: run for name, run in runs.items() if plot.column in run}
        if not having:
            continue
        path = out_dir / f"{plot.stem}.{figure_format}"
        figure = _figure(plot, having, runs, time_s, settings, order)
        figure.savefig(path, format=figure_format, dpi=_DPI,
                       metadata={"Creator": "pneusus-hil"} if figure_format != "png" else None)
        written.append(path)
    return written


# --- layouts --------------------------------------------------------------------------------


def _figure(plot: _Plot, having: Mapping[str, Run], runs: Mapping[str, Run],
            time_s: np.ndarray, settings: KpiSettings, order: Mapping[str, int]) -> Figure:
    if plot.layout == "valve":
        return _valve_figure(plot, having, runs, time_s, settings, order)
    if plot.layout == "funnel":
        return _funnel_figure(plot, having, runs, time_s, settings, order)
    return _zoom_figure(plot, having, runs, time_s, settings, order)


def _new_figure(height_in: float) -> Figure:
    figure = Figure(figsize=(_WIDTH_IN, height_in), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _zoom_figure(plot: _Plot, having: Mapping[str, Run], runs: Mapping[str, Run],
                 time_s: np.ndarray, settings: KpiSettings, order: Mapping[str, int]) -> Figure:
    """All runs; below, when one run sets the scale, the others on theirs in steady state."""
    start_s = steady_from_s(settings, time_s)
    zoomed = _zoom_set(having, plot.column, start_s)
    figure = _new_figure(6.4 if zoomed else 3.9)
    axes = figure.subplots(2 if zoomed else 1, 1, squeeze=False)[:, 0]
    off_scale = _off_scale({name: _peak(run[plot.column]) for name, run in having.items()})
    _panel(axes[0], plot, having, runs, time_s, settings, order, off_scale,
           (float(time_s[0]), float(time_s[-1])))
    axes[0].set_title(plot.title)
    if zoomed:
        window = (start_s, float(time_s[-1]))
        shown = {name: having[name] for name in zoomed}
        _panel(axes[1], plot, shown, runs, time_s, settings, order, set(), window,
               fit_references=False)
        left_out = [display_name(name) for name in having if name not in zoomed]
        axes[1].set_title(f"zoom from {start_s:.2g} s, without {', '.join(left_out)}",
                          fontsize="medium")
    axes[-1].set_xlabel("time $t$ (s)")
    _legend(figure, order)
    return figure


def _funnel_figure(plot: _Plot, having: Mapping[str, Run], runs: Mapping[str, Run],
                   time_s: np.ndarray, settings: KpiSettings,
                   order: Mapping[str, int]) -> Figure:
    """Fig. 4: e1 in the funnel during the transient; e1/ρ(t) against (−κ, κ̄) for the run."""
    figure = _new_figure(6.4)
    top, bottom = figure.subplots(2, 1)
    funnel = settings.performance
    transient_end = min(float(time_s[-1]), 1.25 * steady_from_s(settings, time_s))
    _panel(top, plot, having, runs, time_s, settings, order, set(),
           (float(time_s[0]), transient_end))
    # The funnel sets the scale: a run that leaves it leaves the plot too.
    reach = 1.12 * max(funnel.kappa_upper, funnel.kappa_lower) * funnel.rho_m(float(time_s[0]))
    top.set_ylim(-reach, reach)
    top.set_title(plot.title)
    limit = 1.25 * max(funnel.kappa_upper, funnel.kappa_lower)
    bottom.axhline(funnel.kappa_upper, linestyle="--", **_REFERENCE)
    bottom.axhline(-funnel.kappa_lower, linestyle="--", **_REFERENCE)
    left_out = []
    for name, run in having.items():
        times = np.asarray(run["time_s"], dtype=float)
        rho = np.array([funnel.rho_m(float(t)) for t in times])
        normalised = np.asarray(run[plot.column], dtype=float) / rho
        worst = float(np.nanmax(np.abs(normalised))) if np.any(np.isfinite(normalised)) else 0.0
        if not worst <= 2.0 * limit:
            left_out.append(f"{display_name(name)} (up to {worst:.2g})")
            continue
        _draw_line(bottom, name, order[name], times, normalised,
                   (float(time_s[0]), float(time_s[-1])), label=None)
    bottom.set_ylim(-limit, limit)
    bottom.set_xlim(float(time_s[0]), float(time_s[-1]))
    bottom.set_ylabel(r"$e_1 / \rho(t)$ (–)")
    note = f"; not shown, outside: {', '.join(left_out)}" if left_out else ""
    bottom.set_title(r"$e_1/\rho(t)$, whole run: inside $(-\underline{\kappa}, \bar\kappa)$ "
                     f"(dashed) is inside the funnel{note}", fontsize="medium")
    bottom.grid(True, linewidth=0.5, alpha=0.5)
    bottom.set_xlabel("time $t$ (s)")
    _legend(figure, order)
    return figure


def _valve_figure(plot: _Plot, having: Mapping[str, Run], runs: Mapping[str, Run],
                  time_s: np.ndarray, settings: KpiSettings,
                  order: Mapping[str, int]) -> Figure:
    """Fig. 8: one small panel per active controller for the first second, then all of them in
    steady state."""
    active = [name for name, run in having.items()
              if np.any(np.abs(np.nan_to_num(np.asarray(run[plot.column], dtype=float))) > 0.0)]
    columns = min(max(len(active), 1), 4)
    rows = math.ceil(len(active) / columns) if active else 0
    figure = _new_figure(3.3 + 1.45 * rows)
    grid = figure.add_gridspec(rows + 1, columns, height_ratios=[1.0] * rows + [1.9])
    first_end = min(float(time_s[-1]), float(time_s[0]) + _FIRST_SECOND_S)
    bound = settings.saturation_bound_v
    small: list[Axes] = []
    for position, name in enumerate(active):
        ax = figure.add_subplot(grid[position // columns, position % columns],
                                sharey=small[0] if small else None)
        _decorate_voltage(ax, time_s, runs, settings)
        run = having[name]
        _draw_line(ax, name, order[name], np.asarray(run["time_s"], dtype=float),
                   np.asarray(run[plot.column], dtype=float), (float(time_s[0]), first_end))
        ax.set_xlim(float(time_s[0]), first_end)
        ax.set_ylim(-1.12 * bound, 1.12 * bound)
        ax.set_title(display_name(name), fontsize="medium")
        ax.grid(True, linewidth=0.5, alpha=0.5)
        if position % columns:
            ax.tick_params(labelleft=False)
        small.append(ax)
    if small:
        small[0].set_ylabel("$u$ (V)")
        small[-1].set_xlabel(f"first {_FIRST_SECOND_S:g} s")
    steady = figure.add_subplot(grid[rows, :])
    start_s = steady_from_s(settings, time_s)
    _panel(steady, plot, having, runs, time_s, settings, order, set(),
           (start_s, float(time_s[-1])), fit_references=False)
    steady.set_title(f"from {start_s:.2g} s", fontsize="medium")
    steady.set_xlabel("time $t$ (s)")
    figure.suptitle(plot.title)
    _legend(figure, order)
    return figure


# --- drawing ----------------------------------------------------------------------------------


def _panel(ax: Axes, plot: _Plot, having: Mapping[str, Run], runs: Mapping[str, Run],
           time_s: np.ndarray, settings: KpiSettings, order: Mapping[str, int],
           off_scale_runs: set[str], window: tuple[float, float],
           fit_references: bool = True) -> None:
    """The runs of ``having`` in the time ``window`` on one axes, the y range fitted to the
    runs not off scale (and to the reference lines when ``fit_references``)."""
    low, high = np.inf, -np.inf
    if plot.decorate is not None:
        plot.decorate(ax, time_s, runs, settings)
        if fit_references:
            inside = (time_s >= window[0]) & (time_s <= window[1])
            for line in ax.get_lines():
                y = np.asarray(line.get_ydata(), dtype=float)
                if y.size == len(time_s):
                    y = y[inside]
                if y.size:
                    low, high = min(low, float(np.min(y))), max(high, float(np.max(y)))
    for name, run in having.items():
        values = np.asarray(run[plot.column], dtype=float)
        times = np.asarray(run["time_s"], dtype=float)
        off_scale = name in off_scale_runs
        _draw_line(ax, name, order[name], times, values, window,
                   label=f"{display_name(name)} (off scale)" if off_scale else "")
        inside = np.isfinite(values) & (times >= window[0]) & (times <= window[1])
        if not off_scale and np.any(inside):
            low = min(low, float(np.min(values[inside])))
            high = max(high, float(np.max(values[inside])))
    if np.isfinite(low) and np.isfinite(high):
        span = high - low if high > low else max(abs(high), 1e-12)
        ax.set_ylim(low - 0.06 * span, high + 0.06 * span)
    ax.set_xlim(*window)
    ax.set_ylabel(plot.label)
    ax.grid(True, linewidth=0.5, alpha=0.5)


def _draw_line(ax: Axes, name: str, position: int, times: np.ndarray, values: np.ndarray,
               window: tuple[float, float], label: str | None = "") -> None:
    """One controller's line in its style, markers spread over ``window`` (offset per
    controller so they do not sit on each other)."""
    style = style_of(name, position)
    finite = np.isfinite(values) & np.isfinite(times)
    inside = finite & (times >= window[0] - 1e-12) & (times <= window[1] + 1e-12)
    x, y = _envelope(times[inside], values[inside])
    if x.size == 0:
        return
    spacing = (window[1] - window[0]) / _MARKERS_PER_PANEL
    offset = spacing * (0.2 + 0.6 * ((position * 0.381966) % 1.0))
    marks = np.searchsorted(x, window[0] + offset + spacing * np.arange(_MARKERS_PER_PANEL))
    marks = np.unique(marks[marks < x.size])
    # Solid lines under the dashed ones, so a dashed line on top of a solid one still shows.
    ax.plot(x, y, color=style.color, linewidth=style.width, zorder=1.9 if not style.dashes else 2.1,
            dashes=style.dashes or (None, None), marker=style.marker,
            markevery=list(marks), markersize=5.0, markerfacecolor="white",
            markeredgecolor=style.color, markeredgewidth=1.1,
            label=style.name if label == "" else label)


def _legend(figure: Figure, order: Mapping[str, int]) -> None:
    """One legend for the figure, outside the plots on the right: the reference lines, then
    the controllers in the order of the runs."""
    rank = {display_name(name): position for name, position in order.items()}
    entries: dict[str, object] = {}
    for axes in figure.axes:
        for handle, label in zip(*axes.get_legend_handles_labels(), strict=True):
            if label and not label.startswith("_") and label not in entries:
                entries[label] = handle
    labels = sorted(entries, key=lambda label: (label.removesuffix(" (off scale)") in rank,
                                                rank.get(label.removesuffix(" (off scale)"), -1)))
    figure.legend([entries[label] for label in labels], labels, loc="outside right upper",
                  fontsize="small", handlelength=3.2, frameon=False)


def _zoom_set(having: Mapping[str, Run], column: str, start_s: float) -> list[str]:
    """The runs shown in a zoomed panel: those whose steady-state peak (from ``start_s``) is
    at most 1/_ZOOM_GAP of the largest; empty when no run sets the scale alone."""
    peaks = {}
    for name, run in having.items():
        times = np.asarray(run["time_s"], dtype=float)
        values = np.asarray(run[column], dtype=float)[times >= start_s]
        finite = values[np.isfinite(values)]
        if finite.size and not np.any(np.isinf(values)):
            peaks[name] = float(np.max(np.abs(finite)))
    if len(peaks) < 2:
        return []
    largest = max(peaks.values())
    zoomed = [name for name, peak in peaks.items() if peak * _ZOOM_GAP <= largest]
    return zoomed if 0 < len(zoomed) < len(having) else []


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

