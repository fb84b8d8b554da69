"""The logger process: the only place that calls Rerun during a run.

It opens the sink (checking a viewer's reachability first), logs the series names and colours
once (static), sends the blueprint if asked, then turns every block of rows from the loop into
one ``send_columns`` call per plot. The daemon's state transitions become text-log events and
the emulator's rows drive the 2D quarter car at the display rate. A viewer that goes away is
noticed by a TCP check once a second; from then on rows are counted as lost, not buffered.
"""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import numpy as np
import rerun as rr

from pneusus_hil.telemetry import quarter_car
from pneusus_hil.telemetry.layout import (
    BLUE,
    DAEMON_TIMELINE,
    GREY,
    LAYOUTS,
    LIGHT,
    PLANT_TIMELINE,
    QUARTER_CAR_ENTITY,
    STATE_EVENTS_ENTITY,
)
from pneusus_hil.telemetry.pipe import block_of
from pneusus_hil.telemetry.sink import (
    SinkSettings,
    spawn_viewer,
    unreachable_reason,
    viewer_address,
)
from pneusus_hil.telemetry.stream import StreamSettings

_POLL_S = 0.25
_MAXIMUM_MERGED_ROWS = 4096
FILE_BATCH_ROWS = 1024
"""A file sink sends rows in blocks of at least this many (2 s at 500 Hz), so each plot is
a few large chunks instead of one per 20-40 ms block: nobody watches a file while it is
written, and Rerun's column API makes one chunk per ``send_columns`` call. A viewer sink sends
every block at once (the live view). Not larger: what is held back is sent when the run ends,
and this process runs SCHED_IDLE, so on a busy machine that last piece of work waits (with
4,096 rows the daemon needed more than 3 s to stop here)."""
_VIEWER_CHECK_INTERVAL_S = 1.0
_STATE_NAMES = {0: "INIT", 1: "STANDBY", 2: "ACTIVE", 3: "SAFE"}
DAEMON_TIME_ENTITIES = frozenset({"daemon_state/daemon", "bus_health/daemon"})
"""The daemon plots on the ``daemon_time`` line too, with the rows before the first engagement
(INIT, STANDBY: no plant time yet): the state and the receive failures. The other plots begin
with the engagement, on ``plant_time`` only."""


def run_logger(sink: SinkSettings, stream: StreamSettings, blocks: Any, results: Any) -> None:
    """Read blocks from ``blocks`` (the pipe's reading ``Connection``) until its end (or the
    parent is gone); put "ready" on ``results`` once the sink is open, the counts at the end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent closes us in order
    parent_pid = os.getppid()
    writer = RecordingWriter(sink, stream)
    results.put({"ready": True})
    column_count = len(writer.layout.columns)
    try:
        while True:
            if not blocks.poll(_POLL_S):
                if os.getppid() != parent_pid:
                    writer.problem = writer.problem or "the run's process went away"
                    break
                writer.check_viewer()
                continue
            pieces, ended = _drain(blocks, column_count)
            if pieces:
                writer.write(np.concatenate(pieces) if len(pieces) > 1 else pieces[0])
            writer.check_viewer()
            if ended:  # the loop closed its end: every block has been read
                break
    finally:
        writer.close()
        results.put({"rows_written": writer.rows_written, "problem": writer.problem})


def _drain(blocks: Any, column_count: int) -> tuple[list[np.ndarray], bool]:
    """Every block waiting in the pipe now (up to :data:`_MAXIMUM_MERGED_ROWS` rows), so a
    backlog is sent in few large ``send_columns``; and whether the pipe has ended."""
    pieces: list[np.ndarray] = []
    rows = 0
    while rows < _MAXIMUM_MERGED_ROWS:
        try:
            piece = block_of(blocks.recv_bytes(), column_count)
        except EOFError:
            return pieces, True
        pieces.append(piece)
        rows += len(piece)
        if not blocks.poll(0):
            break
    return pieces, False


def seconds_to_durations(times_s: np.ndarray) -> np.ndarray:
    """Seconds as ``timedelta64[ns]``, rounded to the nearest nanosecond (not truncated)."""
    return np.rint(np.asarray(times_s, dtype=float) * 1e9).astype(np.int64).astype(
        "timedelta64[ns]")


def kept_rows(values: np.ndarray) -> np.ndarray:
    """Which rows of a block of one plot's values to send: all but the interior rows of runs of
    identical rows (NaN equal to NaN). A run keeps its first and its last row, so a line
    through the kept rows is the line through all of them, and the value at any period is the
    last kept row's at or before it."""
    count = len(values)
    if count <= 2:
        return np.ones(count, dtype=bool)
    same = np.all((values[1:] == values[:-1]) | (np.isnan(values[1:]) & np.isnan(values[:-1])),
                  axis=1)
    keep = np.ones(count, dtype=bool)
    keep[1:-1] = ~(same[:-1] & same[1:])  # equal to the previous row and to the next one
    return keep


def _flip(points: np.ndarray) -> np.ndarray:
    """y up (the drawing) to y down (Rerun's 2D view)."""
    flipped = np.array(points, dtype=np.float32)
    flipped[..., 1] *= -1.0
    return flipped


class RecordingWriter:
    """One Rerun recording stream and its sink, fed with blocks of one layout."""

    def __init__(self, sink: SinkSettings, stream: StreamSettings) -> None:
        self.stream = stream
        self.layout = LAYOUTS[stream.source]
        self.rows_written = 0
        self.problem = ""
        self.active = False
        self._is_file = sink.kind == "file"
        self._viewer: tuple[str, int] | None = None
        self._next_viewer_check_s = 0.0
        self._last_state: int | None = None
        self._plot_columns = [
            (plot.entity, np.array([self.layout.index(name) for name in plot.columns]),
             plot.held)
            for plot in self.layout.plots
        ]
        self.recording = rr.RecordingStream(
            stream.application_id, recording_id=stream.recording_id,
            send_properties=stream.send_blueprint,
        )
        self.recording.set_log_time_enabled(False)
        self.recording.set_log_tick_enabled(False)
        self._batch_rows = FILE_BATCH_ROWS if self._is_file else 0
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self._road = quarter_car.RoadHistory(stream.rate_hz)
        self._stride = quarter_car.display_stride(stream.rate_hz)
        try:
            self._open(sink)
            if self.active:
                self._send_static()
        except Exception as error:  # a sink Rerun refuses: report it, never crash the run
            self.problem = f"cannot open the sink: {' '.join(str(error).split())}"
            self.active = False

    # -- sink ------------------------------------------------------------------------------

    def _open(self, sink: SinkSettings) -> None:
        if sink.kind == "file":
            assert sink.path is not None
            sink.path.parent.mkdir(parents=True, exist_ok=True)
            self.recording.save(sink.path)
            self.active = True
            return
        if sink.kind == "url":
            assert sink.url is not None
            url = sink.url
            host, port = viewer_address(url)
            reason = unreachable_reason(host, port)
            if reason:
                self.problem = f"viewer not reachable: {reason}"
                return
        elif sink.kind == "spawn":
            url, reason = spawn_viewer(sink.memory_limit, sink.port)
            if reason:
                self.problem = f"no viewer spawned: {reason}"
                return
            host, port = "127.0.0.1", sink.port
        else:
            self.problem = "telemetry is off"
            return
        self.recording.connect_grpc(url)
        self._viewer = (host, port)
        self._next_viewer_check_s = time.monotonic() + _VIEWER_CHECK_INTERVAL_S
        self.active = True

    def check_viewer(self) -> None:
        """Once a second: is the gRPC viewer still there? If not, stop sending."""
        if self._viewer is None or not self.active:
            return
        now_s = time.monotonic()
        if now_s < self._next_viewer_check_s:
            return
        self._next_viewer_check_s = now_s + _VIEWER_CHECK_INTERVAL_S
        reason = unreachable_reason(*self._viewer)
        if reason:
            self.active = False
            self.problem = f"the viewer went away after {self.rows_written} rows: {reason}"

    def close(self) -> None:
        """Send the rows held back, flush (bounded) and, for a file, write its footer."""
        self._send_pending()
        try:
            if self._is_file:
                self.recording.flush(timeout_sec=10.0)
                self.recording.disconnect()
            elif self.active:
                self.recording.flush(timeout_sec=2.0)
        except Exception as error:
            self.problem = self.problem or f"flushing failed: {' '.join(str(error).split())}"

    # -- data ------------------------------------------------------------------------------

    def _send_static(self) -> None:
        for plot in self.layout.plots:
            style = rr.SeriesLines(
                names=list(plot.names), colors=[list(c) for c in plot.colors],
                interpolation_mode="StepAfter" if plot.held else None)
            self.recording.log(plot.entity, style, static=True)
        if self.layout.source == "emulator":
            drawing = quarter_car.draw(0.0, 0.0, np.zeros(1), np.zeros(1), 0.0)
            base = QUARTER_CAR_ENTITY
            log = self.recording.log
            log(f"{base}/rest", rr.LineStrips2D([_flip(drawing.rest_line)], colors=[GREY],
                                                radii=0.004), static=True)
            # The tyre about its centre, moved per frame by a translation (Transform3D); what
            # changes or is small is logged per frame (a static entry costs a chunk: more).
            log(f"{base}/wheel", rr.LineStrips2D([_flip(drawing.wheel - drawing.wheel_center)],
                                                 colors=[LIGHT], radii=0.02), static=True)
        if self.stream.send_blueprint:
            from pneusus_hil.telemetry.blueprint import build_blueprint

            self.recording.send_blueprint(build_blueprint())

    def write(self, block: np.ndarray) -> None:
        """Log one block of rows (or count it as lost when the sink is off); a file sink holds
        blocks back until :data:`FILE_BATCH_ROWS` rows are together (or it closes)."""
        if not self.active:
            return
        if self._batch_rows:
            self._pending.append(block)
            self._pending_rows += len(block)
            if self._pending_rows >= self._batch_rows:
                self._send_pending()
            return
        self._send(block)

    def _send_pending(self) -> None:
        if not self._pending:
            return
        pending = self._pending
        block = np.concatenate(pending) if len(pending) > 1 else pending[0]
        self._pending, self._pending_rows = [], 0
        if self.active:
            self._send(block)

    def _send(self, block: np.ndarray) -> None:
        try:
            if self.layout.source == "daemon":
                self._write_daemon(block)
            else:
                self._write_emulator(block)
        except Exception as error:
            self.active = False
            self.problem = f"Rerun refused a block: {' '.join(str(error).split())}"
            return
        self.rows_written += len(block)

    def _send_plots(self, block: np.ndarray, times: dict[str, np.ndarray],
                    only: frozenset[str] | None = None,
                    extra_times: dict[str, dict[str, np.ndarray]] | None = None) -> None:
        """One ``send_columns`` per plot (of ``only``, if given); ``times`` maps each time line
        to the rows' times (s), ``extra_times`` adds time lines for some entities.
        A run of identical rows of a held plot (:attr:`Plot.held`) is sent as its first and last
        row (:func:`kept_rows`): counters, states and held adaptations cost two rows instead of
        one per period."""
        for entity, columns, held in self._plot_columns:
            if only is not None and entity not in only:
                continue
            entity_times = {**times, **(extra_times or {}).get(entity, {})}
            values = block[:, columns]
            keep = kept_rows(values) if held else np.ones(len(values), dtype=bool)
            indexes = [rr.TimeColumn(name, duration=seconds_to_durations(seconds[keep]))
                       for name, seconds in entity_times.items()]
            self.recording.send_columns(
                entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values[keep])
            )

    def _write_daemon(self, block: np.ndarray) -> None:
        plant_s = block[:, self.layout.index("plant_time_s")]
        daemon_s = block[:, self.layout.index("daemon_time_s")]
        engaged = np.isfinite(plant_s)
        if engaged.any():
            # daemon_time only where it says more than plant_time (= daemon_time - the time of
            # the first engagement): every chunk of a plot costs its schema in the file.
            self._send_plots(block[engaged], {PLANT_TIMELINE: plant_s[engaged]},
                             extra_times={entity: {DAEMON_TIMELINE: daemon_s[engaged]}
                                          for entity in DAEMON_TIME_ENTITIES})
        if not engaged.all():
            waiting = ~engaged
            self._send_plots(block[waiting], {DAEMON_TIMELINE: daemon_s[waiting]},
                             only=DAEMON_TIME_ENTITIES)
        self._log_state_changes(block, plant_s, daemon_s)

    def _log_state_changes(self, block: np.ndarray, plant_s: np.ndarray,
                           daemon_s: np.ndarray) -> None:
        states = block[:, self.layout.index("daemon_state")].astype(int)
        previous = np.concatenate(([self._last_state if self._last_state is not None else -1],
                                   states[:-1]))
        for row in np.flatnonzero(states != previous):
            old = _STATE_NAMES.get(int(previous[row]), "start")
            new = _STATE_NAMES.get(int(states[row]), str(states[row]))
            self.recording.set_time(DAEMON_TIMELINE, duration=float(daemon_s[row]))
            if np.isfinite(plant_s[row]):
                self.recording.set_time(PLANT_TIMELINE, duration=float(plant_s[row]))
            else:
                self.recording.disable_timeline(PLANT_TIMELINE)
            level = "WARN" if new == "SAFE" else "INFO"
            self.recording.log(STATE_EVENTS_ENTITY, rr.TextLog(f"{old} -> {new}", level=level))
        self._last_state = int(states[-1])

    def _write_emulator(self, block: np.ndarray) -> None:
        layout = self.layout
        time_s = block[:, layout.index("time_s")]
        self._send_plots(block, {PLANT_TIMELINE: time_s})
        columns = [layout.index(name) for name in (
            "time_s", "body_height_m", "wheel_height_m", "road_height_m", "bellow_pressure_pa")]
        for t_s, body_m, wheel_m, road_m, pressure_pa in block[:, columns]:
            self._road.add(float(t_s), float(road_m))
            if round(t_s * self.stream.rate_hz) % self._stride == 0:
                self._draw(float(t_s), float(body_m), float(wheel_m), float(pressure_pa))

    def _draw(self, t_s: float, body_m: float, wheel_m: float, pressure_pa: float) -> None:
        """One frame of the quarter car: the road, the bellow in its pressure's colour, the
        tyre's vertical offset (its circle is static) and the body box."""
        heights, ages = self._road.arrays(t_s)
        drawing = quarter_car.draw(body_m, wheel_m, heights, ages, pressure_pa)
        recording = self.recording
        recording.set_time(PLANT_TIMELINE, duration=t_s)
        base = QUARTER_CAR_ENTITY
        recording.log(f"{base}/road", rr.LineStrips2D([_flip(drawing.road)], colors=[GREY],
                                                      radii=0.012))
        recording.log(f"{base}/bellow", rr.LineStrips2D(
            [_flip(drawing.bellow)], colors=[drawing.bellow_color], radii=0.015))
        wheel_y = float(drawing.wheel_center[1])
        recording.log(f"{base}/wheel", rr.Transform3D(translation=[0.0, -wheel_y, 0.0]))
        recording.log(f"{base}/body", rr.Boxes2D(
            centers=[_flip(drawing.body_center)], half_sizes=[drawing.body_half_size],
            colors=[BLUE], radii=0.01))
