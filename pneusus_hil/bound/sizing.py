"""Valve sizing: the comfort bound and the controllers as the valve grows.

For every valve flow gain q (kg/(s V)) and voltage limit u_B (V) the scenario is changed in the
plant *and* in what the controllers are told (``nominal.valve_flow_gain_kg_s_v``,
``saturation_bound_v``: a bigger valve comes with a controller designed for it), every
controller is run and the bound is computed (warm-started from the best of them). Passive does
not use the valve: it is one line. The best controller is chosen per point from the data (the
lowest Wk RMS that did not diverge), so a controller registered later takes part by itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneusus_hil.bound.problem import BoundError, BoundSettings, Report
from pneusus_hil.bound.run import (
    COMFORT_KPI,
    REFERENCE_CONTROLLER,
    compute_bound,
    format_percent,
)
from pneusus_hil.sim.scenario import Scenario


@dataclass
class SizingPoint:
    """One valve: gain (kg/(s V)), voltage limit (V) and the Wk RMS (m/s^2) of everything.

    Attributes:
        flow_gain_kg_s_v, voltage_limit_v: the valve.
        passive_wk_m_s2: passive (independent of the valve).
        controller_wk_m_s2: per controller, NaN when it diverged.
        bound_wk_m_s2: the bound's, NaN when the solver gave none (``bound_note`` says why).
        bound_improved: the optimum beat its warm start.
        bound_note: how to read the bound value (or the solver's failure).
        wall_time_s: time for this point.
    """

    flow_gain_kg_s_v: float
    voltage_limit_v: float
    passive_wk_m_s2: float
    controller_wk_m_s2: dict[str, float] = field(default_factory=dict)
    bound_wk_m_s2: float = math.nan
    bound_improved: bool = False
    bound_note: str = ""
    wall_time_s: float = 0.0

    def best_controller(self) -> tuple[str, float]:
        """(name, Wk RMS) of the best controller that did not diverge (passive excluded)."""
        finite = {name: value for name, value in self.controller_wk_m_s2.items()
                  if math.isfinite(value)}
        if not finite:
            return "-", math.nan
        name = min(finite, key=finite.__getitem__)
        return name, finite[name]


def sized_scenario(scenario: Scenario, flow_gain_kg_s_v: float,
                   voltage_limit_v: float) -> Scenario:
    """``scenario`` with the valve of gain ``flow_gain_kg_s_v`` and limit ``voltage_limit_v``
    in the plant and in the controllers' parameters."""
    controller = scenario.controller
    return dataclasses.replace(
        scenario,
        name=f"{scenario.name}-q{flow_gain_kg_s_v:g}-u{voltage_limit_v:g}",
        plant=dataclasses.replace(scenario.plant, valve_flow_gain_kg_s_v=flow_gain_kg_s_v),
        controller=dataclasses.replace(
            controller,
            saturation_bound_v=voltage_limit_v,
            nominal=dataclasses.replace(controller.nominal,
                                        valve_flow_gain_kg_s_v=flow_gain_kg_s_v),
        ),
    )


def run_sizing(
    scenario: Scenario,
    rate_hz: float,
    flow_gains_kg_s_v: Sequence[float],
    voltage_limits_v: Sequence[float],
    controllers: Sequence[str],
    settings: BoundSettings | None = None,
    duration_s: float | None = None,
    report: Report | None = None,
) -> list[SizingPoint]:
    """Every (voltage limit, flow gain) point, in that order; a failed bound is NaN with the
    solver's message in ``bound_note``, never an exception."""
    import time

    points = []
    total = len(flow_gains_kg_s_v) * len(voltage_limits_v)
    for limit in voltage_limits_v:
        for gain in flow_gains_kg_s_v:
            started = time.perf_counter()
            if report is not None:
                report(f"[{len(points) + 1}/{total}] valve {gain:g} kg/(s V), u_B {limit:g} V")
            sized = sized_scenario(scenario, gain, limit)
            try:
                result = compute_bound(sized, rate_hz, settings, controllers,
                                       duration_s=duration_s, report=None)
            except BoundError as error:
                # No bound: run the controllers alone so the point still has them.
                from pneusus_hil.sim.comparison import run_comparison

                comparison = run_comparison(sized, [REFERENCE_CONTROLLER, *controllers],
                                            rate_hz, duration_s)
                wk = _controller_wk(comparison.kpis, {
                    n: r.divergence_time_s for n, r in comparison.runs.items()
                    if r.divergence_time_s is not None})
                point = SizingPoint(gain, limit, wk.pop(REFERENCE_CONTROLLER),
                                    wk, bound_note=f"no bound: {error}")
            else:
                wk = _controller_wk(result.controller_kpis, result.diverged)
                point = SizingPoint(gain, limit, wk.pop(REFERENCE_CONTROLLER),
                                    {n: wk[n] for n in controllers if n in wk},
                                    result.wk_m_s2, result.improved, result.note)
            point.wall_time_s = time.perf_counter() - started
            if report is not None:
                name, best = point.best_controller()
                report(f"    passive {point.passive_wk_m_s2:.4g}, best {name} {best:.4g}, "
                       f"bound {point.bound_wk_m_s2:.4g} m/s^2 ({point.wall_time_s:.1f} s)")
            points.append(point)
    return points


def _controller_wk(kpis: dict[str, dict[str, float]],
                   diverged: dict[str, float]) -> dict[str, float]:
    return {name: (math.nan if name in diverged else values.get(COMFORT_KPI, math.nan))
            for name, values in kpis.items()}


def gain_for_change(points: Sequence[SizingPoint], voltage_limit_v: float, target: float,
                    which: str = "best") -> tuple[float, str]:
    """Smallest flow gain (kg/(s V)) at which ``which`` ("best" controller or "bound") reaches
    a Wk change against passive of ``target`` (e.g. -0.5), interpolated linearly in log gain
    between the two grid points around the first crossing, and how it was found:
    ``"interpolated"``, ``"at or below"`` (already at the smallest gain of the sweep) or
    ``"never"`` (NaN: not within the sweep)."""
    rows = sorted((p for p in points if p.voltage_limit_v == voltage_limit_v),
                  key=lambda p: p.flow_gain_kg_s_v)
    previous: tuple[float, float] | None = None
    for point in rows:
        value = point.best_controller()[1] if which == "best" else point.bound_wk_m_s2
        change = value / point.passive_wk_m_s2 - 1.0
        if not math.isfinite(change):
            continue
        if change <= target:
            if previous is None:
                return point.flow_gain_kg_s_v, "at or below"
            gain0, change0 = previous
            fraction = (change0 - target) / (change0 - change)
            return float(math.exp(math.log(gain0) + fraction * (
                math.log(point.flow_gain_kg_s_v) - math.log(gain0)))), "interpolated"
        previous = (point.flow_gain_kg_s_v, change)
    return math.nan, "never"


def sizing_table(points: Sequence[SizingPoint], controllers: Sequence[str]) -> str:
    """Markdown: one row per valve, Wk RMS (m/s^2) and change against passive."""
    header = ["valve gain kg/(s V)", "u_B V", "passive", *controllers, "best controller",
              "bound"]
    lines = ["| " + " | ".join(header) + " |", "|---:|---:|" + "---:|" * (len(header) - 2)]
    for p in points:
        def cell(value: float, passive: float = p.passive_wk_m_s2) -> str:
            if not math.isfinite(value):
                return "-"
            return f"{value:.3f} ({format_percent(value / passive - 1.0)})"

        name, best = p.best_controller()
        bound = cell(p.bound_wk_m_s2) + ("" if p.bound_improved or not math.isfinite(
            p.bound_wk_m_s2) else " (warm start)")
        lines.append("| " + " | ".join([
            f"{p.flow_gain_kg_s_v:g}", f"{p.voltage_limit_v:g}", f"{p.passive_wk_m_s2:.3f}",
            *(cell(p.controller_wk_m_s2.get(c, math.nan)) for c in controllers),
            f"{name} {cell(best)}", bound]) + " |")
    return "\n".join(lines)


def write_sizing_plot(points: Sequence[SizingPoint], controllers: Sequence[str], path: Path,
                      title: str) -> Path:
    """Wk RMS against valve flow gain (log axis), one panel per voltage limit: the bound, the
    controllers, the best controller per point, passive as a line, -50 % dotted. The axis ends
    at 1.5 x passive; a controller above it is marked "(partly off scale)"."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    limits = list(dict.fromkeys(p.voltage_limit_v for p in points))
    figure = Figure(figsize=(9.0, 4.2 * len(limits)), dpi=110)
    FigureCanvasAgg(figure)
    axes_list = figure.subplots(len(limits), 1, squeeze=False)[:, 0]
    markers = "osD^v<>ph*"
    for axes, limit in zip(axes_list, limits, strict=True):
        rows = sorted((p for p in points if p.voltage_limit_v == limit),
                      key=lambda p: p.flow_gain_kg_s_v)
        gains = np.array([p.flow_gain_kg_s_v for p in rows])
        passive = float(np.mean([p.passive_wk_m_s2 for p in rows]))
        axes.axhline(passive, color="tab:gray", linewidth=1.2, label="passive")
        axes.axhline(0.5 * passive, color="tab:gray", linewidth=0.8, linestyle=":",
                     label="-50 % against passive")
        top = 1.5 * passive
        for index, name in enumerate(controllers):
            values = np.array([p.controller_wk_m_s2.get(name, math.nan) for p in rows])
            off = bool(np.any(values[np.isfinite(values)] > top))
            axes.plot(gains, np.minimum(values, top), marker=markers[index % len(markers)],
                      markersize=4, linewidth=0.8,
                      label=name + (" (partly off scale)" if off else ""))
        axes.plot(gains, [p.best_controller()[1] for p in rows], color="tab:blue",
                  linewidth=2.2, alpha=0.35, label="best controller")
        axes.plot(gains, [p.bound_wk_m_s2 for p in rows], color="black", linewidth=1.8,
                  marker="s", markersize=4, label="bound (full preview)")
        axes.set_xscale("log")
        axes.set_xlabel("valve flow gain kg/(s V)", fontsize=8)
        axes.set_ylabel("ISO 2631-1 Wk RMS m/s^2", fontsize=8)
        axes.set_ylim(0.0, top * 1.02)
        axes.set_title(f"{title}, u_B = {limit:g} V", fontsize=9)
        axes.grid(True, which="both", linewidth=0.3)
        axes.tick_params(labelsize=7)
        axes.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    figure.tight_layout()
    figure.savefig(path)
    return path
