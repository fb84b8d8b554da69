"""The daemon process: the only impure loop. Bus, monotonic clock and recording live here.

Event-driven on the sensor frame with a watchdog: ``recv`` waits at most until the core's next
deadline (watchdog or status schedule, absolute times from one monotonic start, so the
schedule does not drift); every received frame goes to :class:`DaemonCore`, whatever it returns
is packed (E2E counter and CRC) and sent. Handling one sensor frame for longer than a control
period counts as an overrun. A send or receive error is counted and the loop goes on: a peer
that disappears and comes back is recovered without a restart.

Before the bus is opened the ``[security]`` key is loaded (a missing, malformed or
world-accessible key file stops the start with one line) with the freshness value stored by the
previous run; after every accepted supervisor request the new freshness value is stored
(:mod:`pneusus_hil.daemon.authentication`).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType

import can

from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec, FramePacker
from pneusus_hil.can.frames import SensorFrame
from pneusus_hil.can.recording import FrameRecorder
from pneusus_hil.can.transport import open_bus
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.daemon.authentication import open_request_verifier
from pneusus_hil.daemon.config import DaemonConfig
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.timing import DurationHistogram
from pneusus_hil.telemetry.probes import DaemonProbe

_MAXIMUM_WAIT_S = 0.05
#: Lock-step: wall-clock silence after which the frame time advances (the watchdog still works).
LOCKSTEP_SILENCE_S = 2.0


@dataclass
class DaemonSummary:
    """What a finished daemon run reports (counts; latencies in s)."""

    received_frames: int = 0
    sent_frames: int = 0
    bus_errors: int = 0
    overruns: int = 0
    control_steps: int = 0
    engagements: int = 0
    handling_times_s: DurationHistogram = field(default_factory=DurationHistogram)
    """Time spent handling each sensor frame (bounded: a histogram, not a list)."""
    telemetry: str = ""
    """The telemetry's one-line report (rows written or lost); "" when it is off."""


def core_settings_from(config: DaemonConfig) -> CoreSettings:
    """The control core's settings from a validated daemon configuration."""
    return CoreSettings(
        controller=config.daemon.controller,
        rate_hz=float(config.daemon.rate_hz),
        controller_parameters=ControllerParameters(),
        state_machine=config.state_machine,
        safety=config.safety,
        estimator=config.estimator,
        validator=config.validator,
        sensor_timeout_periods=config.daemon.sensor_timeout_periods,
    )


def run_daemon(
    config: DaemonConfig,
    stop: threading.Event | None = None,
    duration_s: float | None = None,
    lockstep: bool = False,
    recording_id: str | None = None,
    send_blueprint: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> DaemonSummary:
    """Run until ``stop`` is set, SIGTERM/SIGINT arrives or ``duration_s`` has passed.

    ``lockstep``: the core runs on frame time (one control period per received sensor frame)
    instead of the wall clock, so a lock-step emulator that is slower or jittery in wall time
    gives exactly the offline result; after ``LOCKSTEP_SILENCE_S`` of wall-clock silence the
    frame time advances by the silence, so the watchdog still reaches SAFE.

    Telemetry (``[telemetry]``): one probe call per iteration copies a row into a block for
    a separate logger process; ``recording_id`` joins the emulator's recording,
    ``send_blueprint`` sends the viewer layout (one process per recording does).
    ``clock`` is the monotonic clock in s (injected, as the emulator's).
    """
    codec = Codec.from_dbc(config.daemon.dbc_path or DEFAULT_DBC_PATH)
    verifier, freshness = open_request_verifier(config.security, codec, config.source)
    core = DaemonCore(core_settings_from(config), codec, verifier)
    packer = FramePacker(codec)
    stop = stop or threading.Event()
    _install_signal_handlers(stop)
    # Before joining the bus: frames queued while the logger process starts would be a backlog.
    telemetry = _open_telemetry(config, recording_id, send_blueprint)
    try:
        bus = open_bus(config.bus)
    except BaseException:
        if telemetry is not None:
            telemetry.close()
        raise
    if verifier is None and not config.daemon.auto_engage:
        print("pneusus-hil: warning: no security.key_path: every supervisor request is "
              "rejected, so the daemon never engages", file=sys.stderr, flush=True)
    recorder = FrameRecorder.open([config.log.candump_path]) if config.log.candump_path else None
    summary = DaemonSummary()
    start_s = clock()
    sensor_id = codec.spec(SensorFrame).arbitration_id
    frame_time_s = 0.0
    last_activity_s = 0.0
    try:
        while not stop.is_set():
            now_s = clock() - start_s
            if duration_s is not None and now_s >= duration_s:
                break
            wait_s = min(max(core.next_deadline_s() - now_s, 0.0), _MAXIMUM_WAIT_S)
            if lockstep:
                wait_s = _MAXIMUM_WAIT_S
            try:
                message = bus.recv(timeout=wait_s)
            except can.CanError:
                summary.bus_errors += 1
                message = None
            handling_started = time.perf_counter()
            now_s = clock() - start_s
            if lockstep:
                wall_s = now_s
                if message is not None and message.arbitration_id == sensor_id:
                    frame_time_s += core.period_s
                    last_activity_s = wall_s
                elif wall_s - last_activity_s > LOCKSTEP_SILENCE_S:
                    frame_time_s += wall_s - last_activity_s
                    last_activity_s = wall_s
                now_s = frame_time_s
            if message is not None and message.is_error_frame:
                message = None
            if message is not None:
                summary.received_frames += 1
                if recorder is not None:
                    recorder.record(message, now_s)
            out = core.iterate(now_s, message)
            if message is not None and freshness is not None and verifier is not None:
                freshness.save(verifier.latest_freshness_value)
            for frame in out:
                packed = packer.pack(frame, now_s)
                try:
                    bus.send(packed)
                    summary.sent_frames += 1
                except can.CanError:
                    summary.bus_errors += 1
                if recorder is not None:
                    recorder.record(packed, now_s)
            if out and message is not None:
                handling_s = time.perf_counter() - handling_started
                summary.handling_times_s.add(handling_s)
                if handling_s > core.period_s:
                    core.counters.overruns += 1
            if telemetry is not None:
                telemetry.after_iteration(now_s, core, out, handling_started)
    finally:
        bus.shutdown()
        if recorder is not None:
            recorder.close()
        if telemetry is not None:
            summary.telemetry = telemetry.close().line()
    summary.overruns = core.counters.overruns
    summary.control_steps = core.counters.control_steps
    summary.engagements = core.counters.engagements
    return summary


def _open_telemetry(config: DaemonConfig, recording_id: str | None,
                    send_blueprint: bool) -> DaemonProbe | None:
    """The telemetry probe of ``[telemetry]`` (``None`` when the sink is off)."""
    from pneusus_hil.telemetry.stream import new_recording_id

    return DaemonProbe.open(config.telemetry, recording_id or new_recording_id(), send_blueprint,
                            float(config.daemon.rate_hz),
                            ControllerParameters().desired_height_m)


def _install_signal_handlers(stop: threading.Event) -> None:
    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
