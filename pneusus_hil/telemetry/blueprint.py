"""The viewer layout of a pneusus-hil recording (imported by the logger process only).

Left column: the animated quarter car, the daemon state and its transitions, loop timing and
bus health. Right: a grid of the control plots (body displacement with the PPF bounds,
tracking error, body acceleration, RSD/RTF, valve voltage requested/commanded/applied,
Nussbaum ζ and N(ζ), θ, the estimator against the truth and its error). Every plot shows the
``plant_time`` time line, on which daemon and emulator align.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from pneusus_hil.telemetry import quarter_car
from pneusus_hil.telemetry.layout import (
    PLANT_TIMELINE,
    QUARTER_CAR_ENTITY,
    STATE_EVENTS_ENTITY,
    TIME_SERIES_GROUPS,
)

_SIDE_GROUPS = ("daemon_state", "loop_timing", "loop_overruns", "bus_health")


def _series_view(group: str, title: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=f"/{group}", name=title,
                              plot_legend=rrb.PlotLegend(visible=True))


def build_blueprint() -> rrb.Blueprint:
    """The blueprint sent once per recording (by the daemon in the demo)."""
    titles = dict(TIME_SERIES_GROUPS)
    car = rrb.Spatial2DView(
        origin=f"/{QUARTER_CAR_ENTITY}",
        name=f"Quarter car (heights ×{quarter_car.DISPLAY_GAIN:g})",
        visual_bounds=rrb.VisualBounds2D(x_range=quarter_car.VIEW_X_RANGE_M,
                                         y_range=quarter_car.VIEW_Y_RANGE_M),
    )
    events = rrb.TextLogView(origin=f"/{STATE_EVENTS_ENTITY}", name="State transitions")
    side = rrb.Vertical(
        car,
        *(_series_view(group, titles[group]) for group in _SIDE_GROUPS),
        events,
        row_shares=[3, 1, 1, 1, 1.5, 1],
    )
    plots = rrb.Grid(
        *(_series_view(group, title) for group, title in TIME_SERIES_GROUPS
          if group not in _SIDE_GROUPS),
        grid_columns=2,
    )
    return rrb.Blueprint(
        rrb.Horizontal(side, plots, column_shares=[1, 2]),
        rrb.TimePanel(timeline=PLANT_TIMELINE),
        collapse_panels=True,
    )
