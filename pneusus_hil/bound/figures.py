"""The figure of a comfort bound: the optimal run beside passive and the best controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pneusus_hil.analysis.weighting import WEIGHTINGS
from pneusus_hil.bound.run import COMFORT_KPI, REFERENCE_CONTROLLER, BoundResult

_PANELS: tuple[tuple[str, str], ...] = (
    ("weighted", "Wk-weighted body\nacceleration m/s^2"),
    ("body_acceleration_m_s2", "body acceleration\nm/s^2"),
    ("relative_suspension_deflection", "RSD (-)"),
    ("valve_voltage_v", "valve command V"),
)
_STYLES = {"bound": ("black", 1.1), REFERENCE_CONTROLLER: ("tab:gray", 0.9)}


def write_bound_figure(result: BoundResult, path: Path) -> Path:
    """Four panels over time (Wk-weighted and raw body acceleration, RSD, valve command) for
    passive, the warm-start controller and the bound; the legend gives each Wk RMS."""
    runs = {name: result.controller_series[name] for name in
            (REFERENCE_CONTROLLER, result.warm_start) if name in result.controller_series}
    runs["bound"] = result.series
    wk = {name: result.controller_kpis.get(name, {}).get(COMFORT_KPI, np.nan) for name in runs}
    wk["bound"] = result.wk_m_s2
    figure = Figure(figsize=(9.0, 8.0), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(_PANELS), 1, sharex=True)
    for axis, (column, label) in zip(axes, _PANELS, strict=True):
        for name, series in runs.items():
            time_s = np.asarray(series["time_s"], dtype=float)
            if column == "weighted":
                values = WEIGHTINGS["iso_wk"].apply(
                    np.asarray(series["body_acceleration_m_s2"], dtype=float),
                    result.rate_hz)
            else:
                values = np.asarray(series[column], dtype=float)
            colour, width = _STYLES.get(name, ("tab:blue", 0.9))
            axis.plot(time_s, values, color=colour, linewidth=width,
                      label=f"{name} (Wk RMS {wk[name]:.3g} m/s^2)")
        axis.set_ylabel(label, fontsize=8)
        axis.grid(True, linewidth=0.3)
        axis.tick_params(labelsize=7)
    if result.settings.constrain_rsd:
        for level in (-1.0, 1.0):
            axes[2].axhline(level, color="tab:red", linewidth=0.6, linestyle="--")
    for level in (-result.voltage_bound_v, result.voltage_bound_v):
        axes[3].axhline(level, color="tab:red", linewidth=0.6, linestyle="--")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time s", fontsize=8)
    state = "optimum" if result.improved else "warm start kept (optimum was worse)"
    figure.suptitle(f"Comfort bound, {result.scenario}, {result.rate_hz:g} Hz: {state}\n"
                    "best ride found with full preview (a local optimum, not a proof)",
                    fontsize=9)
    figure.tight_layout()
    figure.savefig(path)
    return path
