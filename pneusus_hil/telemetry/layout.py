"""What each process logs: the row layout of its telemetry blocks and the plots (entities).

Pure data, no Rerun import, so the control loop can use it. A *row* is one control period
(daemon) or one plant period (emulator), a fixed tuple of floats in the order of
:attr:`Layout.columns`. The logger process cuts each block of rows into one ``rr.Scalars``
column per :class:`Plot` (one entity per plot, several series per entity), so the loop never
calls Rerun per signal.

Time lines (both ``duration``, SI seconds, stored as integer nanoseconds):

* ``plant_time``: plant time. The emulator logs its t_k = k * period; the daemon logs its own
  clock minus the clock at its first engaged period. The emulator's pre-roll makes the first
  engaged period the command of plant period 0, so in lock-step both processes put period k at
  exactly the same nanosecond. Daemon rows before the first engagement have no plant time.
* ``daemon_time``: the daemon's clock (frame time in lock-step, monotonic time in real time),
  on every row of the daemon state and the bus health, including INIT/STANDBY before the
  engagement (the other daemon plots start at the engagement, on ``plant_time``, which is
  ``daemon_time`` minus the time of the first engagement).

Entity paths end in the process that logs them (``.../daemon``, ``.../emulator``), so a view
with origin ``/body_displacement`` overlays the daemon's measurement and bounds with the
emulator's truth.
"""

from __future__ import annotations

from dataclasses import dataclass

APPLICATION_ID = "pneusus-hil"
"""Rerun application id of every pneusus-hil process (daemon and emulator share it)."""

PLANT_TIMELINE = "plant_time"
DAEMON_TIMELINE = "daemon_time"

Color = tuple[int, int, int]

BLUE: Color = (31, 119, 180)
ORANGE: Color = (255, 127, 14)
GREEN: Color = (44, 160, 44)
RED: Color = (214, 39, 40)
PURPLE: Color = (148, 103, 189)
BROWN: Color = (140, 86, 75)
PINK: Color = (227, 119, 194)
GREY: Color = (127, 127, 127)
OLIVE: Color = (188, 189, 34)
CYAN: Color = (23, 190, 207)
LIGHT: Color = (150, 150, 150)
"""Mid grey: visible on the viewer's dark theme and on the web viewer's light one."""


@dataclass(frozen=True)
class Plot:
    """One entity: several columns of a row plotted as named, coloured series.

    Attributes:
        entity: entity path (no leading slash).
        columns: the row columns shown, in series order (their names carry the units).
        names: legend names, one per column.
        colors: RGB colours, one per column.
        held: values that stay put for long stretches (states, counters, adaptations at a
            bound): drawn as steps, and a run of identical rows is recorded as its first and
            last row (the value at any period is the last recorded row's at or before it).
            Every other plot has one row per period.
    """

    entity: str
    columns: tuple[str, ...]
    names: tuple[str, ...]
    colors: tuple[Color, ...]
    held: bool = False

    def __post_init__(self) -> None:
        if not len(self.columns) == len(self.names) == len(self.colors):
            raise ValueError(f"{self.entity}: columns, names and colours differ in length")


@dataclass(frozen=True)
class Layout:
    """The rows one process sends: column names and the plots cut from them."""

    source: str
    columns: tuple[str, ...]
    plots: tuple[Plot, ...]

    def __post_init__(self) -> None:
        known = set(self.columns)
        for plot in self.plots:
            missing = [name for name in plot.columns if name not in known]
            if missing:
                raise ValueError(f"{plot.entity}: unknown columns {missing}")

    def index(self, column: str) -> int:
        """Position of ``column`` in a row."""
        return self.columns.index(column)

    def plot(self, entity: str) -> Plot:
        """The plot logged at ``entity``."""
        for plot in self.plots:
            if plot.entity == entity:
                return plot
        raise KeyError(entity)


DAEMON_COLUMNS: tuple[str, ...] = (
    "daemon_time_s",
    "plant_time_s",
    "measured_body_height_m",
    "ppf_upper_bound_m",
    "ppf_lower_bound_m",
    "tracking_error_m",
    "funnel_upper_m",
    "funnel_lower_m",
    "estimated_body_acceleration_m_s2",
    "requested_valve_voltage_v",
    "commanded_valve_voltage_v",
    "nussbaum_zeta",
    "nussbaum_gain",
    "theta",
    "estimated_body_velocity_m_s",
    "estimated_wheel_velocity_m_s",
    "handling_latency_s",
    "period_jitter_s",
    "overrun_count",
    "timeout_count",
    "crc_failure_count",
    "length_failure_count",
    "repeated_counter_count",
    "sequence_failure_count",
    "out_of_range_count",
    "lost_frame_count",
    "daemon_state",
)
"""One daemon control period. Controller signals are NaN in periods the controller did not run."""

DAEMON_LAYOUT = Layout(
    source="daemon",
    columns=DAEMON_COLUMNS,
    plots=(
        Plot("body_displacement/daemon",
             ("measured_body_height_m", "ppf_upper_bound_m", "ppf_lower_bound_m"),
             ("x1 measured (sensor) [m]", "PPF upper bound x_d + κ̄ρ [m]",
              "PPF lower bound x_d − κρ [m]"),
             (ORANGE, RED, RED)),
        Plot("tracking_error/daemon",
             ("tracking_error_m", "funnel_upper_m", "funnel_lower_m"),
             ("e1 = x1 − x_d [m]", "κ̄ρ(t) [m]", "−κρ(t) [m]"),
             (BLUE, RED, RED)),
        Plot("body_acceleration/daemon", ("estimated_body_acceleration_m_s2",),
             ("body acceleration, estimate [m/s²]",), (ORANGE,)),
        Plot("valve_voltage/daemon",
             ("requested_valve_voltage_v", "commanded_valve_voltage_v"),
             ("requested by the controller [V]", "commanded (safety gate) [V]"),
             (GREY, BLUE)),
        Plot("nussbaum/daemon", ("nussbaum_zeta", "nussbaum_gain"),
             ("ζ", "N(ζ)"), (PURPLE, GREEN), held=True),
        Plot("theta/daemon", ("theta",), ("θ",), (BROWN,), held=True),
        Plot("estimator/body_velocity/daemon", ("estimated_body_velocity_m_s",),
             ("x2 estimate [m/s]",), (ORANGE,)),
        Plot("estimator/wheel_velocity/daemon", ("estimated_wheel_velocity_m_s",),
             ("x4 estimate [m/s]",), (ORANGE,)),
        Plot("loop_timing/daemon", ("handling_latency_s", "period_jitter_s"),
             ("handling latency [s]", "period jitter [s]"), (BLUE, ORANGE)),
        Plot("loop_overruns/daemon", ("overrun_count",), ("loop overruns (cumulative)",),
             (BLUE,), held=True),
        Plot("bus_health/daemon",
             ("timeout_count", "crc_failure_count", "length_failure_count",
              "repeated_counter_count", "sequence_failure_count", "out_of_range_count",
              "lost_frame_count"),
             ("sensor timeouts", "CRC failures", "length failures", "repeated counters",
              "sequence failures", "out of range", "lost frames"),
             (RED, ORANGE, BROWN, PURPLE, PINK, OLIVE, CYAN), held=True),
        Plot("daemon_state/daemon", ("daemon_state",),
             ("state (0 INIT, 1 STANDBY, 2 ACTIVE, 3 SAFE)",), (BLUE,), held=True),
    ),
)

EMULATOR_PLANT_COLUMNS: tuple[str, ...] = (
    "time_s",
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
    "road_height_m",
    "body_acceleration_m_s2",
    "relative_suspension_deflection",
    "relative_tire_force",
    "valve_voltage_v",
)
"""The columns of the emulator's recorded rows (``emulator_series.csv``, named as the plant
stepper's columns, the voltage as applied) that its telemetry shows."""

EMULATOR_COLUMNS: tuple[str, ...] = (
    *EMULATOR_PLANT_COLUMNS,
    "missed_period_count",
    "invalid_command_count",
    "unanswered_command_count",
)
"""One plant period: the shown plant columns and the emulator's command counters."""

EMULATOR_LAYOUT = Layout(
    source="emulator",
    columns=EMULATOR_COLUMNS,
    plots=(
        Plot("body_displacement/emulator", ("body_height_m",), ("x1 true [m]",), (BLUE,)),
        Plot("body_acceleration/emulator", ("body_acceleration_m_s2",),
             ("body acceleration, true [m/s²]",), (BLUE,)),
        Plot("suspension/emulator",
             ("relative_suspension_deflection", "relative_tire_force"),
             ("RSD", "RTF"), (GREEN, PURPLE)),
        Plot("valve_voltage/emulator", ("valve_voltage_v",), ("applied [V]",), (GREEN,)),
        Plot("estimator/body_velocity/emulator", ("body_velocity_m_s",),
             ("x2 true [m/s]",), (BLUE,)),
        Plot("estimator/wheel_velocity/emulator", ("wheel_velocity_m_s",),
             ("x4 true [m/s]",), (BLUE,)),
        Plot("bus_health/emulator",
             ("missed_period_count", "invalid_command_count", "unanswered_command_count"),
             ("emulator: periods without a command", "emulator: invalid commands",
              "emulator: unanswered commands"),
             (GREY, PINK, BROWN), held=True),
    ),
)

ESTIMATOR_ERROR_PLOT = Plot(
    "estimator/error",
    ("body_velocity_error_m_s", "wheel_velocity_error_m_s"),
    ("x2 estimate − true [m/s]", "x4 estimate − true [m/s]"),
    (RED, ORANGE),
)
"""Written after a run from both processes' series (see :mod:`pneusus_hil.telemetry.merge`)."""

LAYOUTS: dict[str, Layout] = {layout.source: layout for layout in (DAEMON_LAYOUT, EMULATOR_LAYOUT)}

TIME_SERIES_GROUPS: tuple[tuple[str, str], ...] = (
    ("body_displacement", "Body displacement x1 and the PPF bounds [m]"),
    ("tracking_error", "Tracking error e1 and the funnel [m]"),
    ("body_acceleration", "Body acceleration [m/s²]"),
    ("suspension", "RSD and RTF"),
    ("valve_voltage", "Valve voltage: requested, commanded, applied [V]"),
    ("nussbaum", "Nussbaum ζ and N(ζ)"),
    ("theta", "Adaptive θ"),
    ("estimator/body_velocity", "Estimator: body velocity x2 [m/s]"),
    ("estimator/wheel_velocity", "Estimator: wheel velocity x4 [m/s]"),
    ("estimator/error", "Estimator error (estimate − true) [m/s]"),
    ("loop_timing", "Loop timing: latency and period jitter [s]"),
    ("loop_overruns", "Loop overruns"),
    ("bus_health", "Bus health: failures by kind"),
    ("daemon_state", "Daemon state"),
)
"""Entity groups shown as one time-series view each, with their titles."""

QUARTER_CAR_ENTITY = "quarter_car"
STATE_EVENTS_ENTITY = "daemon_state/events"
