"""The daemon process: the only impure loop. Bus, monotonic clock, recording and signals live here.

Event-driven on the sensor frame with a watchdog: ``recv`` waits at most until the core's next
deadline (watchdog or status schedule, absolute times from one monotonic start, so the
schedule does not drift) and never longer than one control period; every received frame goes
to :meth:`DaemonCore.iterate`, whatever it returns is packed (E2E counter and CRC) and sent.
Handling one sensor frame for longer than a control period counts as an overrun.

The process never dies with the valve open (the fail-safe design, see the README):

* **Every way out** of the loop (a stop request, the duration, SIGTERM, SIGINT, an unexpected
  exception) ends with :meth:`DaemonCore.fail_safe`: one 0 V command in state SAFE and the
  status frames are attempted on the bus, then the recording is flushed (at a line boundary),
  telemetry closed and the bus shut down. SIGTERM and SIGINT stop the loop within one period.
* **Degraded modes instead of crashes** (:mod:`pneusus_hil.daemon.resilient_io`): a lost bus or
  broker is reopened with back-off while SAFE; a failed recording stops recording; a freshness
  store that cannot be written refuses supervisor requests until it can; a failing telemetry
  probe turns telemetry off. Each is reported in one line on stderr and, while it lasts, as the
  INTERNAL fault bit of the status frame.

Exit codes (:attr:`DaemonSummary.exit_code`, returned by ``pneusus-hil run``): 0 stopped
(SIGTERM, ``--duration-s``, a stop request), 130 SIGINT, 1 an unexpected failure inside the loop
(after the 0 V frame; systemd's ``Restart=on-failure`` brings the daemon back), 2 a bad
configuration or a bus that cannot be opened at start (not restarted).

Before the bus is opened the ``[security]`` key is loaded (a missing, malformed or
world-accessible key file stops the start with one line) with the freshness value stored by the
previous run (:mod:`pneusus_hil.daemon.authentication`).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType

from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec, FramePacker
from pneusus_hil.can.frames import FaultFlag, Frame, SensorFrame
from pneusus_hil.can.recording import FrameRecorder, epoch_offset_now
from pneusus_hil.can.transport import ConnectInterruptedError, open_bus_within
from pneusus_hil.daemon.authentication import open_request_verifier
from pneusus_hil.daemon.config import DaemonConfig
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.core_settings import EstimationCounts
from pneusus_hil.daemon.frame_authentication import open_frame_authentication
from pneusus_hil.daemon.frame_rate import FrameRateCheck
from pneusus_hil.daemon.resilient_io import BusLink, FreshnessPersistence, SafeRecording
from pneusus_hil.daemon.timing import DurationHistogram
from pneusus_hil.runtime import freeze_start_objects
from pneusus_hil.telemetry.probes import DaemonProbe

#: Lock-step: wall-clock silence after which the frame time advances (the watchdog still works).
LOCKSTEP_SILENCE_S = 2.0
#: Longest wait for the bus (or the loopback broker) to answer at start, in s.
CONNECT_TIMEOUT_S = 5.0

EXIT_STOPPED = 0
EXIT_FAILURE = 1
EXIT_INTERRUPTED = 130


@dataclass
class DaemonSummary:
    """What a finished daemon run reports (counts; latencies in s)."""

    received_frames: int = 0
    sent_frames: int = 0
    bus_errors: int = 0
    reconnects: int = 0
    overruns: int = 0
    control_steps: int = 0
    engagements: int = 0
    held_periods: int = 0
    """Periods run on the held estimate (a sensor frame missing or late)."""
    bridged_periods: int = 0
    """Those beyond the 2-period hold, bridged because the road model allowed it."""
    safe_episodes: dict[str, int] = field(default_factory=dict)
    """Entries into SAFE while running, by cause."""
    computation_failures: int = 0
    """Control periods whose arithmetic failed (each one ended in SAFE at 0 V)."""
    frame_rate_warning: str = ""
    """The warning of :mod:`pneusus_hil.daemon.frame_rate` ("" when the rate was right or the
    run was lock-step)."""
    static_pressure_warning: str = ""
    """The static-pressure reference's warning that ``zero`` mode meets a real corner
    (:attr:`~pneusus_hil.estimation.static_pressure.StaticPressureEstimator.zero_mode_warning`;
    "" when the readings fit the mode)."""
    estimation: EstimationCounts = field(default_factory=EstimationCounts)
    """Rejected height samples and estimator restarts over the run."""
    handling_times_s: DurationHistogram = field(default_factory=DurationHistogram)
    """Time spent handling each sensor frame (bounded: a histogram, not a list)."""
    telemetry: str = ""
    """The telemetry's one-line report (rows written or lost); "" when it is off."""
    exit_code: int = EXIT_STOPPED
    failure: str = ""
    """The one line of an unexpected failure ("" when there was none)."""


def core_settings_from(config: DaemonConfig) -> CoreSettings:
    """The control core's settings from a validated daemon configuration."""
    return CoreSettings(
        controller=config.daemon.controller,
        rate_hz=float(config.daemon.rate_hz),
        controller_parameters=config.controller,
        state_machine=config.state_machine,
        safety=config.safety,
        estimator=config.estimator,
        validator=config.validator,
        static_pressure=config.static_pressure,
        stuck_readings=config.stuck_readings,
        sensor_timeout_periods=config.daemon.sensor_timeout_periods,
        bridge_limit_periods=config.daemon.bridge_limit_periods,
        bridge_road_class=config.daemon.bridge_road_class,
    )


def report_line(text: str) -> None:
    """One line on stderr, as every report of the daemon."""
    print(f"pneusus-hil: {text}", file=sys.stderr, flush=True)


class _Stopper:
    """The stop request: an event plus the signal that set it (SIGINT means exit 130)."""

    def __init__(self, stop: threading.Event | None) -> None:
        self.event = stop or threading.Event()
        self.signal_number: int | None = None

    def is_set(self) -> bool:
        return self.event.is_set()

    def install(self) -> Callable[[], None]:
        """SIGTERM/SIGINT set the event; returns a function that restores the old handlers."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def handler(signum: int, frame: FrameType | None) -> None:
            self.signal_number = signum
            self.event.set()

        previous = {number: signal.signal(number, handler)
                    for number in (signal.SIGTERM, signal.SIGINT)}

        def restore() -> None:
            for number, action in previous.items():
                signal.signal(number, action)

        return restore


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
    verifier, store = open_request_verifier(config.security, codec, config.source)
    persistence = FreshnessPersistence(store, report_line) if store is not None else None
    streams = open_frame_authentication(config.security, codec, config.source)
    core = DaemonCore(core_settings_from(config), codec, verifier, persistence,
                      sensor_verifier=streams.sensor_verifier,
                      command_sender=streams.command_sender)
    stopper = _Stopper(stop)
    restore_signals = stopper.install()
    summary = DaemonSummary()
    try:
        # Before joining the bus: frames queued while the logger process starts would be a
        # backlog.
        telemetry = _open_telemetry(config, recording_id, send_blueprint)
        try:
            bus = open_bus_within(config.bus, CONNECT_TIMEOUT_S, stopper.is_set)
        except ConnectInterruptedError:
            if telemetry is not None:
                summary.telemetry = telemetry.close().line()
            summary.exit_code = _stop_code(stopper)
            return summary
        except BaseException:
            if telemetry is not None:
                telemetry.close()
            raise
        if verifier is None and not config.daemon.auto_engage:
            report_line("warning: no security.key_path: every supervisor request is rejected, "
                        "so the daemon never engages")
        link = BusLink(bus, config.bus, report_line, stopper.is_set, clock)
        # Epoch timestamps: the core's time plus the wall clock's whole second now (recording.py).
        recorder = FrameRecorder.open([config.log.candump_path],
                                      epoch_offset_s=epoch_offset_now()) \
            if config.log.candump_path else None
        recording = SafeRecording(recorder, report_line)
        loop = _Loop(core, FramePacker(codec), link, recording, telemetry, summary, clock,
                     lockstep, persistence)
        freeze_start_objects()  # no 100 ms full collection inside the loop
        try:
            loop.run(stopper, duration_s)
            summary.exit_code = _stop_code(stopper)
        except Exception as error:  # a bug or an I/O failure nothing else caught
            where = traceback.extract_tb(error.__traceback__)[-1]
            summary.failure = (f"internal failure: {type(error).__name__}: "
                               f"{' '.join(str(error).split())} (at {where.filename}:"
                               f"{where.lineno}); valve commanded to 0 V, SAFE")
            summary.exit_code = EXIT_FAILURE
        finally:
            loop.finish(FaultFlag.INTERNAL if summary.exit_code == EXIT_FAILURE
                        else FaultFlag.NONE)
    finally:
        restore_signals()
    return summary


def _stop_code(stopper: _Stopper) -> int:
    return EXIT_INTERRUPTED if stopper.signal_number == signal.SIGINT else EXIT_STOPPED


class _Loop:
    """The loop's state: the core, its I/O and the counts (see :func:`run_daemon`)."""

    def __init__(self, core: DaemonCore, packer: FramePacker, link: BusLink,
                 recording: SafeRecording, telemetry: DaemonProbe | None,
                 summary: DaemonSummary, clock: Callable[[], float], lockstep: bool,
                 persistence: FreshnessPersistence | None) -> None:
        self.core = core
        self.packer = packer
        self.link = link
        self.recording = recording
        self.telemetry = telemetry
        self.summary = summary
        self.clock = clock
        self.lockstep = lockstep
        self.persistence = persistence
        self.start_s = clock()
        self.now_s = 0.0
        self._sensor_id = core.codec.spec(SensorFrame).arbitration_id
        self._frame_time_s = 0.0
        self._last_activity_s = 0.0
        self._losses = 0
        self._frame_rate = None if lockstep else FrameRateCheck(core.period_s)
        self._judging_static_pressure = core.static_pressure.zero_mode_judging

    def run(self, stopper: _Stopper, duration_s: float | None) -> None:
        core, summary = self.core, self.summary
        while not stopper.is_set():
            wall_s = self.clock() - self.start_s
            if duration_s is not None and wall_s >= duration_s:
                return
            wait_s = core.period_s
            if not self.lockstep:
                wait_s = min(max(core.next_deadline_s() - wall_s, 0.0), core.period_s)
            message = self.link.recv(wait_s)
            handling_started = time.perf_counter()
            self.now_s = self._time_of(message)
            if self.link.losses != self._losses:  # the bus went away: SAFE until it is back
                self._losses = self.link.losses
                core.fail_safe(FaultFlag.SENSOR_TIMEOUT | FaultFlag.INTERNAL)
            if message is not None and message.is_error_frame:
                message = None
            if message is not None:
                summary.received_frames += 1
                self.recording.record(message, self.now_s)
                if self._frame_rate is not None and message.arbitration_id == self._sensor_id:
                    warning = self._frame_rate.update(self.now_s)
                    if warning is not None:
                        report_line(warning)
                        summary.frame_rate_warning = warning
            out = core.iterate(self.now_s, message)
            self._send(out)
            if self._judging_static_pressure:  # the first frames only
                self._report_static_pressure()
            if out and message is not None:
                handling_s = time.perf_counter() - handling_started
                summary.handling_times_s.add(handling_s)
                if handling_s > core.period_s:
                    core.counters.overruns += 1
            core.degraded = (self.recording.failed or not self.link.connected
                             or (self.persistence is not None and self.persistence.failing))
            if self.telemetry is not None:
                self._probe(out, handling_started)

    def _report_static_pressure(self) -> None:
        """Report the static-pressure reference's warning once it has judged the first
        frames (:attr:`~pneusus_hil.estimation.static_pressure.StaticPressureEstimator.
        zero_mode_warning`); after that the loop no longer asks."""
        reference = self.core.static_pressure
        self._judging_static_pressure = reference.zero_mode_judging
        if not self._judging_static_pressure and reference.zero_mode_warning:
            self.summary.static_pressure_warning = reference.zero_mode_warning
            report_line(f"warning: {reference.zero_mode_warning}")

    def _time_of(self, message: object) -> float:
        """The core's time: the wall clock since start, or frame time in lock-step."""
        wall_s = self.clock() - self.start_s
        if not self.lockstep:
            return wall_s
        if message is not None and getattr(message, "arbitration_id", None) == self._sensor_id:
            self._frame_time_s += self.core.period_s
            self._last_activity_s = wall_s
        elif wall_s - self._last_activity_s > LOCKSTEP_SILENCE_S:
            self._frame_time_s += wall_s - self._last_activity_s
            self._last_activity_s = wall_s
        return self._frame_time_s

    def _send(self, frames: list[Frame]) -> None:
        for frame in frames:
            packed = self.packer.pack(frame, self.now_s)
            if self.link.send(packed):
                self.summary.sent_frames += 1
                self.recording.record(packed, self.now_s)

    def _probe(self, out: list[Frame], handling_started: float) -> None:
        assert self.telemetry is not None
        try:
            self.telemetry.after_iteration(self.now_s, self.core, out, handling_started)
        except Exception as error:
            report_line(f"telemetry stopped ({type(error).__name__}: {error}); the daemon keeps "
                        "controlling")
            telemetry, self.telemetry = self.telemetry, None
            try:
                self.summary.telemetry = telemetry.close().line()
            except Exception:
                self.summary.telemetry = "telemetry: stopped after a failure"

    def finish(self, reason: FaultFlag) -> None:
        """The last frames (0 V, SAFE), then flush and close everything; never raises."""
        core, summary = self.core, self.summary
        try:
            self._send(core.fail_safe(reason))
        except Exception as error:
            report_line(f"the final 0 V command could not be sent ({type(error).__name__})")
        self.recording.close()
        if self.telemetry is not None:
            try:
                summary.telemetry = self.telemetry.close().line()
            except Exception as error:
                summary.telemetry = f"telemetry: closing failed ({type(error).__name__})"
        self.link.close()
        summary.bus_errors = self.link.errors
        summary.reconnects = self.link.reconnects
        summary.overruns = core.counters.overruns
        summary.control_steps = core.counters.control_steps
        summary.engagements = core.counters.engagements
        summary.held_periods = core.counters.held_periods
        summary.bridged_periods = core.counters.bridged_periods
        summary.safe_episodes = dict(core.counters.safe_episodes)
        summary.computation_failures = core.counters.computation_failures
        summary.estimation = core.estimation_counts()


def _open_telemetry(config: DaemonConfig, recording_id: str | None,
                    send_blueprint: bool) -> DaemonProbe | None:
    """The telemetry probe of ``[telemetry]`` (``None`` when the sink is off)."""
    from pneusus_hil.telemetry.stream import new_recording_id

    return DaemonProbe.open(config.telemetry, recording_id or new_recording_id(), send_blueprint,
                            float(config.daemon.rate_hz),
                            config.controller.desired_height_m)
