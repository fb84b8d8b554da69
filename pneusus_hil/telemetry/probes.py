"""One cheap call per period that turns a core's state into a telemetry row.

:class:`DaemonProbe` is called by the daemon loop once per loop iteration; when the iteration
ran a control period (its first output frame is a valve command) it copies one row of
:data:`~pneusus_hil.telemetry.layout.DAEMON_COLUMNS` into the batcher. :class:`EmulatorProbe`
is called after each plant period and copies the row the emulator core just recorded. Neither
calls Rerun; both read only what the cores already hold.
"""

from __future__ import annotations

import math
import time
from typing import Any

from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.telemetry.channel import TelemetryChannel, TelemetryReport
from pneusus_hil.telemetry.layout import EMULATOR_PLANT_COLUMNS
from pneusus_hil.telemetry.sink import SinkSettings
from pneusus_hil.telemetry.stream import StreamSettings

NAN = math.nan
_NO_SIGNALS: dict[str, float] = {}


def _estimate_of(core: Any) -> tuple[float, float, float]:
    """Body velocity, wheel velocity (m/s) and body acceleration (m/s²) of the core's latest
    estimate (``core.last_estimate``); NaN before the first."""
    estimate = core.last_estimate
    if estimate is None:
        return NAN, NAN, NAN
    return (estimate.body_velocity_m_s, estimate.wheel_velocity_m_s,
            estimate.body_acceleration_m_s2)


class DaemonProbe:
    """Rows of the daemon's control periods into a :class:`TelemetryChannel`.

    Args:
        channel: where the rows go.
        period_s: the control period (s), for the period jitter.
        desired_height_m: x_d, so the PPF bounds can be drawn around the body height (m).
    """

    def __init__(self, channel: TelemetryChannel, period_s: float,
                 desired_height_m: float) -> None:
        self.channel = channel
        self.period_s = period_s
        self.desired_height_m = desired_height_m
        self._engaged_at_s: float | None = None
        self._control_steps = 0
        self._previous_start_s: float | None = None
        self._watchdog_periods = 0
        self._previous_without_frame = False

    @classmethod
    def open(cls, sink: SinkSettings, recording_id: str, send_blueprint: bool, rate_hz: float,
             desired_height_m: float) -> DaemonProbe | None:
        """A probe with its logger process (started and ready), or ``None`` when off."""
        if not sink.enabled:
            return None
        stream = StreamSettings("daemon", rate_hz, recording_id, send_blueprint)
        channel = TelemetryChannel(sink, stream)
        channel.wait_ready()
        return cls(channel, 1.0 / rate_hz, desired_height_m)

    def after_iteration(self, now_s: float, core: Any, out: list[Any],
                        handling_started_s: float) -> None:
        """One loop iteration at core time ``now_s`` (s) produced ``out`` (frames).

        ``handling_started_s`` is the ``time.perf_counter()`` at which the iteration's handling
        began; latency is measured up to this call, jitter between successive periods (none
        around a watchdog period, which is a timeout).
        """
        if not out or type(out[0]) is not ValveCommandFrame:
            return
        latency_s = time.perf_counter() - handling_started_s
        previous_start_s = self._previous_start_s
        self._previous_start_s = handling_started_s
        counters = core.counters
        watchdog_periods = getattr(counters, "watchdog_periods", 0)
        without_frame = watchdog_periods != self._watchdog_periods  # no sensor frame came
        after_gap = without_frame or self._previous_without_frame
        self._watchdog_periods, self._previous_without_frame = watchdog_periods, without_frame
        jitter_s = NAN  # a watchdog period is a timeout (bus health), not jitter
        if previous_start_s is not None and not after_gap:
            jitter_s = handling_started_s - previous_start_s - self.period_s
        ran_controller = counters.control_steps != self._control_steps
        self._control_steps = counters.control_steps
        if self._engaged_at_s is None and counters.engagements > 0:
            self._engaged_at_s = now_s
        plant_time_s = NAN if self._engaged_at_s is None else now_s - self._engaged_at_s
        output = core.last_output
        signals = output.signals if ran_controller else _NO_SIGNALS
        get = signals.get
        upper_m = get("funnel_upper_m", NAN)
        lower_m = get("funnel_lower_m", NAN)
        sensor = core.monitor.latest(SensorFrame)
        body_velocity, wheel_velocity, body_acceleration = _estimate_of(core)
        counts = core.monitor.counts(SensorFrame)
        desired_m = self.desired_height_m
        self.channel.append((
            now_s,
            plant_time_s,
            sensor.body_height_m if sensor is not None else NAN,
            desired_m + upper_m,
            desired_m + lower_m,
            get("tracking_error_m", NAN),
            upper_m,
            lower_m,
            body_acceleration,
            output.valve_voltage_v if ran_controller else NAN,
            core.last_voltage_v,
            get("nussbaum_zeta", NAN),
            get("nussbaum_gain", NAN),
            get("theta", NAN),
            body_velocity,
            wheel_velocity,
            latency_s,
            jitter_s,
            counters.overruns,
            counts.timeout,
            counts.crc,
            counts.length,
            counts.repeated,
            counts.sequence,
            counts.out_of_range,
            counts.lost_frames,
            int(core.state),
        ))

    def close(self) -> TelemetryReport:
        """Flush, stop the logger, report."""
        return self.channel.close()


class EmulatorProbe:
    """Rows of the emulator's plant periods (true states, applied voltage, counters)."""

    def __init__(self, channel: TelemetryChannel) -> None:
        self.channel = channel
        self._columns: list[Any] | None = None
        self._last_index = 0

    @classmethod
    def open(cls, sink: SinkSettings, recording_id: str, send_blueprint: bool,
             rate_hz: float) -> EmulatorProbe | None:
        """A probe with its logger process (started and ready), or ``None`` when off."""
        if not sink.enabled:
            return None
        stream = StreamSettings("emulator", rate_hz, recording_id, send_blueprint)
        channel = TelemetryChannel(sink, stream)
        channel.wait_ready()
        return cls(channel)

    def after_advance(self, core: Any) -> None:
        """Copy the row the core recorded in its last :meth:`advance` (if it recorded one)."""
        index = core.index
        if index == self._last_index:
            return  # diverged: nothing recorded
        self._last_index = index
        if self._columns is None:
            # The core's recorded columns (one array per column, allocated once per run).
            self._columns = [core.stepper.column_buffer(name) for name in EMULATOR_PLANT_COLUMNS]
        row = [column[index - 1] for column in self._columns]
        row += (core.missed_periods, core.invalid_commands, core.unanswered_commands)
        self.channel.append(row)

    def close(self) -> TelemetryReport:
        """Flush, stop the logger, report."""
        return self.channel.close()
