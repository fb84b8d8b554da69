"""The viewer layout of a pneusus-hil recording (imported by the logger process only).

Left column: the animated quarter car, the daemon state and its transitions, loop timing, bus
health with the loop overruns. Right: a grid of the control plots (body displacement with the
PPF bounds, tracking error, body acceleration, RSD/RTF, valve voltage requested/commanded/applied,
Nussbaum ζ and N(ζ), θ, the estimator against the truth and its error). Every plot shows the
``plant_time`` time line, on which daemon and emulator align.

Readable without touching it (:func:`views`): the initial transient (x1(0) = 5 cm on the paper
scenario) would set every plot's scale, so each view shows either the whole run on a fixed,
physically meant range (the funnel's end around x_d, the Nussbaum pair, the four daemon states),
the whole run where its shape is the point (tracking error with the funnel, valve voltage with
the early saturation, RSD/RTF, θ, the counters), or a trailing window of :data:`WINDOW_S` before
the time cursor (the newest data while a run streams in, the run's end when a file is opened)
scaled to what is in it. No view has a legend over its curves: the title names each series by
its colour (hovering shows the full names). The side and time panels start collapsed so the
plots get the screen. Checked in Chromium (software rasteriser) with ``rerun --serve-web``.
"""

from __future__ import annotations

from dataclasses import dataclass

import rerun.blueprint as rrb

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.telemetry import quarter_car
from pneusus_hil.telemetry.layout import (
    PLANT_TIMELINE,
    QUARTER_CAR_ENTITY,
    STATE_EVENTS_ENTITY,
)

_SIDE_GROUPS = ("daemon_state", "loop_timing", "bus_health")
WINDOW_S = 2.0
"""Trailing window of the views scaled to their data, in s."""


@dataclass(frozen=True)
class View:
    """How one time-series group is shown.

    Attributes:
        group: the entity group (origin ``/group``).
        title: the view's name (units in brackets).
        y_range: fixed vertical range (low, high) in the group's unit; ``None`` scales to the
            data shown.
        window_s: show only the last ``window_s`` s before the time cursor; ``None`` the run.
        legend: the legend's corner (``RightTop``...), ``None`` for no legend.
        also: further groups shown in the same view (every view costs the recording its
            blueprint entries, so small counters share one).
    """

    group: str
    title: str
    y_range: tuple[float, float] | None = None
    window_s: float | None = None
    legend: str | None = None
    also: tuple[str, ...] = ()


def views(parameters: ControllerParameters | None = None) -> tuple[View, ...]:
    """Every time-series view, its range from the controller's funnel and valve limit."""
    parameters = parameters or ControllerParameters()
    funnel = parameters.performance
    edge_m = funnel.kappa_upper * funnel.rho_inf_m
    x_d = parameters.desired_height_m
    window = f", last {WINDOW_S:g} s"
    return (
        View("body_displacement",
             "Body displacement x1: measured orange, true blue, PPF bounds red; zoomed to the "
             "funnel's end [m]", (x_d - 2.0 * edge_m, x_d + 3.0 * edge_m)),
        View("tracking_error", "Tracking error e1 blue and the funnel red, whole run [m]"),
        View("body_acceleration", f"Body acceleration: estimate orange, true blue{window} "
             "[m/s²]", window_s=WINDOW_S),
        View("suspension", "RSD green and RTF purple, |value| <= 1 [-]"),
        View("valve_voltage", "Valve voltage: requested grey, commanded blue, applied green "
             "[V]"),
        View("nussbaum", "Nussbaum: ζ purple, N(ζ) green", (-3.0, 4.5)),
        View("theta", "Adaptive θ"),
        View("estimator/body_velocity", f"Estimator: body velocity x2, estimate orange, true "
             f"blue{window} [m/s]", window_s=WINDOW_S),
        View("estimator/wheel_velocity", f"Estimator: wheel velocity x4, estimate orange, "
             f"true blue{window} [m/s]", window_s=WINDOW_S),
        View("estimator/error", f"Estimator error: x2 red, x4 orange (estimate − true)"
             f"{window} [m/s]", window_s=WINDOW_S),
        View("loop_timing", f"Loop timing: handling latency blue, period jitter orange"
             f"{window} [s]", window_s=WINDOW_S),
        View("bus_health", "Bus health: receive failures and missed commands by kind (0 is "
             "good), loop overruns blue (handling > one period) [counts]",
             also=("loop_overruns",)),
        View("daemon_state", "Daemon state: 0 INIT, 1 STANDBY, 2 ACTIVE, 3 SAFE",
             (-0.5, 3.5)),
    )


def _series_view(view: View) -> rrb.TimeSeriesView:
    legend = (rrb.PlotLegend(visible=False) if view.legend is None
              else rrb.PlotLegend(corner=view.legend, visible=True))
    options: dict[str, object] = {}
    if view.y_range is not None:
        options["axis_y"] = rrb.ScalarAxis(range=view.y_range, zoom_lock=False)
    if view.window_s is not None:
        options["time_ranges"] = rrb.VisibleTimeRange(
            PLANT_TIMELINE,
            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-view.window_s),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        )
    contents = ["$origin/**", *(f"/{group}/**" for group in view.also)]
    return rrb.TimeSeriesView(origin=f"/{view.group}", name=view.title, plot_legend=legend,
                              contents=contents, **options)  # type: ignore[arg-type]


def build_blueprint(parameters: ControllerParameters | None = None) -> rrb.Blueprint:
    """The blueprint sent once per recording (by the daemon in the demo)."""
    shown = {view.group: view for view in views(parameters)}
    car = rrb.Spatial2DView(
        origin=f"/{QUARTER_CAR_ENTITY}",
        name=f"Quarter car (heights ×{quarter_car.DISPLAY_GAIN:g})",
        visual_bounds=rrb.VisualBounds2D(x_range=quarter_car.VIEW_X_RANGE_M,
                                         y_range=quarter_car.VIEW_Y_RANGE_M),
    )
    events = rrb.TextLogView(origin=f"/{STATE_EVENTS_ENTITY}", name="State transitions")
    side = rrb.Vertical(
        car,
        *(_series_view(shown[group]) for group in _SIDE_GROUPS),
        events,
        row_shares=[3, 1, 1, 1.6, 1.2],
    )
    plots = rrb.Grid(
        *(_series_view(view) for view in shown.values() if view.group not in _SIDE_GROUPS),
        grid_columns=2,
    )
    return rrb.Blueprint(
        rrb.Horizontal(side, plots, column_shares=[1, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=PLANT_TIMELINE, state="collapsed"),
    )
