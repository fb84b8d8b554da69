"""The plant emulator's impure loops: an :class:`EmulatorCore` on a python-can bus.

Two modes (:func:`run_emulator`):

* **lock-step** (:func:`run_lockstep`, deterministic, as fast as both processes allow). Per
  period k: send the sensor frame of t_k (E2E counter c_k), wait (at most
  ``command_timeout_s``) for a valid ValveCommand whose ``sensor_counter`` is c_k, apply it,
  advance one period. An answer that does not come counts as missed; the hold rule of the core
  applies (held for 3 periods, then 0 V). The monitor's time is the plant time, so a silence
  of more than 3 periods resynchronises the command counter (a restarted daemon is accepted).
* **real time** (:func:`run_realtime`): wall-clock paced on absolute deadlines
  ``start + k * period_s`` (``time.monotonic``, drift-free, never skipping a period: when late
  it catches up). At deadline k+1 the plant is integrated over period k with the latest valid
  command received during it, then the sensor frame of t_k+1 is sent. Lateness (how long after
  its deadline each frame went out) is recorded, not printed.

**Pre-roll** (both modes; ``preroll_timeout_s = 0`` disables it): the plant stays frozen at
t = 0 and the t = 0 sensor frame is sent again (a new E2E counter each time) until a valid
command answering it reports ``daemon_state == ACTIVE``; that command is the command of
period 0. So the controller's engagement coincides with plant t = 0. In lock-step, until the
first valid command of any kind has arrived, each pre-roll frame waits only one period for its
answer (a daemon that is starting sees frames at the control rate); from then on it waits up
to ``command_timeout_s``, so the daemon's first ACTIVE answer is never overtaken by the next
frame. If no ACTIVE command comes within ``preroll_timeout_s`` the run starts anyway and the
report says so.

**Faults** (the scenario's ``[[faults]]``, :mod:`plant_emulator.faults`): sensor and valve
faults act in the core in both modes; bus faults (drop, delay and jitter, CRC, counter, length,
Data ID, babbling node) only in real time, where delayed and babbling frames are sent when due.
Lock-step refuses them (its daemon runs on frame time and would not see a lost frame as late).
The pre-roll is free of bus faults.

**Authenticated sensor frames** (the core's ``sensor_sender``): each sensor frame is followed by
its SensorAuthentication frame; under bus faults the authentication frame shares the sensor
frame's fate (dropped with it, delayed by the same amount, sent right after it), and babbling
frames get none.

:func:`write_results` writes the KPIs (JSON, NaN as null), the true-state series (CSV) and a
run report (JSON) to an output directory.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import can
import numpy as np

from plant_emulator.core import EmulatorCore
from plant_emulator.faults import Delivery, DeliveryQueue
from pneusus_hil.can import e2e
from pneusus_hil.can.codec import FramePacker
from pneusus_hil.can.frames import ControllerLayoutFrame, ValveCommandFrame
from pneusus_hil.errors import ConfigError

MODES: tuple[str, ...] = ("lockstep", "realtime")
#: Lock-step pre-roll: until the daemon first answers, one sensor frame at most every this many
#: s. A daemon whose bus is open but whose loop has not started yet (imports, the estimator's
#: design, a loaded host) queues every frame sent meanwhile and would then run control periods
#: on that backlog of identical frames, ahead of the plant: the run would no longer be the
#: offline one. Measured with three busy processes on the 2 cores: a backlog of ~700 frames.
PREROLL_PROBE_S = 0.05

Clock = Callable[[], float]


class PeriodProbe(Protocol):
    """Called after each plant period (:class:`pneusus_hil.telemetry.probes.EmulatorProbe`)."""

    def after_advance(self, core: EmulatorCore) -> None:
        """The core has just recorded one period."""

KPI_FILE = "emulator_kpis.json"
SERIES_FILE = "emulator_series.csv"
REPORT_FILE = "emulator_run.json"


@dataclass(frozen=True)
class ServiceSettings:
    """How the emulator runs on the bus.

    Attributes:
        mode: "lockstep" or "realtime".
        command_timeout_s: lock-step: longest wait for the answer to one sensor frame (s).
        preroll_timeout_s: longest pre-roll before the run starts anyway (s); 0 disables it.
        late_threshold_periods: real time: a frame sent more than this fraction of a period
            after its deadline counts as late.
        peer_timeout_s: after the pre-roll, a controller that sends no valid command for this
            long (wall-clock s) is gone: the run ends and the report says so (0: wait forever).
    """

    mode: str = "lockstep"
    command_timeout_s: float = 1.0
    preroll_timeout_s: float = 10.0
    late_threshold_periods: float = 0.1
    peer_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError("--mode", self.mode, f"allowed: {', '.join(MODES)}")
        if not (math.isfinite(self.command_timeout_s) and 0.0 < self.command_timeout_s <= 60.0):
            raise ConfigError("--command-timeout-s", self.command_timeout_s,
                              "allowed: > 0 and <= 60 s")
        if not (math.isfinite(self.preroll_timeout_s) and 0.0 <= self.preroll_timeout_s <= 3600):
            raise ConfigError("--preroll-timeout-s", self.preroll_timeout_s,
                              "allowed: 0 (no pre-roll) to 3600 s")
        if not (math.isfinite(self.late_threshold_periods) and self.late_threshold_periods > 0):
            raise ConfigError("late_threshold_periods", self.late_threshold_periods,
                              "allowed: > 0")
        if not (math.isfinite(self.peer_timeout_s) and 0.0 <= self.peer_timeout_s <= 3600):
            raise ConfigError("--peer-timeout-s", self.peer_timeout_s,
                              "allowed: 0 (wait forever) to 3600 s")


@dataclass
class RunReport:
    """What happened on the bus during one run (counts, times in s)."""

    mode: str
    scenario: str
    rate_hz: float
    periods: int = 0
    sensor_frames_sent: int = 0
    preroll_frames: int = 0
    engaged: bool = False
    """An ACTIVE command arrived in the pre-roll (False also when the pre-roll is disabled)."""
    missed_answers: int = 0
    """Lock-step: sensor frames whose answer did not come within the command timeout."""
    applied_commands: int = 0
    missed_periods: int = 0
    closed_periods: int = 0
    """Periods with the valve closed by the hold rule (no valid command for > 3 periods)."""
    invalid_commands: int = 0
    unanswered_commands: int = 0
    late_periods: int = 0
    lateness_p50_s: float = math.nan
    lateness_p99_s: float = math.nan
    lateness_max_s: float = math.nan
    wall_time_s: float = 0.0
    divergence_time_s: float | None = None
    divergence_reason: str = ""
    stopped_early: bool = False
    """The run was stopped (signal) before its end; the results cover the periods run."""
    peer_lost: bool = False
    """The controller sent no valid command for ``peer_timeout_s``: the run ended early."""
    peer_fingerprint: int | None = None
    """Set when the controller's wire layout differs from ours: the run ended at once."""
    monitor: dict[str, int] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)
    """Per scheduled fault (``"index:kind"``): frames or periods it acted on."""

    def to_json(self) -> dict[str, object]:
        """A JSON-ready dict (NaN as null)."""
        return {key: _json_value(value) for key, value in dataclasses.asdict(self).items()}


def run_emulator(core: EmulatorCore, bus: can.BusABC, settings: ServiceSettings,
                 clock: Clock = time.monotonic, stop: threading.Event | None = None,
                 probe: PeriodProbe | None = None) -> RunReport:
    """Run ``core`` to its end (or until ``stop`` is set) on ``bus``; return the report.

    ``probe`` (telemetry) is called after every plant period with the core; it copies the
    recorded row into a block for a separate logger process, nothing more.
    """
    if settings.mode == "lockstep":
        return run_lockstep(core, bus, settings, clock, stop, probe)
    return run_realtime(core, bus, settings, clock, stop, probe)


def run_lockstep(core: EmulatorCore, bus: can.BusABC, settings: ServiceSettings,
                 clock: Clock = time.monotonic, stop: threading.Event | None = None,
                 probe: PeriodProbe | None = None) -> RunReport:
    """Lock-step run (see the module docstring); the monitor's time is the plant time."""
    stop = stop or threading.Event()
    report = _new_report(core, "lockstep")
    packer = FramePacker(core.codec)
    started = clock()
    _drain(bus, core)
    if settings.preroll_timeout_s > 0.0:
        deadline = clock() + settings.preroll_timeout_s
        was_alive = False
        while not core.peer_layout_differs:
            alive = core.monitor_counts().accepted > 0
            if alive and not was_alive:
                # A daemon that started slowly may still be answering a backlog of pre-roll
                # frames; answers are matched by a 4-bit counter, so a backlog of 16 would
                # alias. Let it drain (0.1 s of quiet: a preempted daemon pauses for tens of
                # ms) before the next frame.
                _drain_until_quiet(core, bus, clock, max(25.0 * core.period_s, 0.1), deadline)
            was_alive = alive
            _publish(core, bus, packer, report, expect=True)
            report.preroll_frames += 1
            wait_s = settings.command_timeout_s if alive else max(core.period_s, PREROLL_PROBE_S)
            _await_answer(core, bus, clock, min(wait_s, max(0.0, deadline - clock())))
            if core.engaged_answer_pending:
                report.engaged = True
                break
            if clock() >= deadline or stop.is_set():
                break
        if not stop.is_set() and not core.peer_layout_differs:
            core.advance()
            if probe is not None:
                probe.after_advance(core)
    last_answer_s = clock()
    while not core.finished and not stop.is_set():
        if core.peer_layout_differs:
            report.peer_fingerprint = core.peer_fingerprint
            break
        _publish(core, bus, packer, report, expect=True)
        if _await_answer(core, bus, clock, settings.command_timeout_s) is None:
            report.missed_answers += 1
            if _peer_gone(settings, clock() - last_answer_s):
                report.peer_lost = True
                break
        else:
            last_answer_s = clock()
        core.advance()
        if probe is not None:
            probe.after_advance(core)
    report.stopped_early = stop.is_set() and not core.finished
    return _finish(core, report, clock() - started)


def run_realtime(core: EmulatorCore, bus: can.BusABC, settings: ServiceSettings,
                 clock: Clock = time.monotonic, stop: threading.Event | None = None,
                 probe: PeriodProbe | None = None) -> RunReport:
    """Wall-clock paced run on absolute deadlines (see the module docstring)."""
    stop = stop or threading.Event()
    report = _new_report(core, "realtime")
    packer = FramePacker(core.codec)
    period_s = core.period_s
    lateness = np.full(core.step_count, np.nan)
    outbox = _Outbox(clock) if core.faults is not None and core.faults.has_bus_faults else None
    _drain(bus, core)
    core.expect_answer_to(None)
    start = clock()
    preroll_deadline = start + settings.preroll_timeout_s
    preroll = settings.preroll_timeout_s > 0.0
    slot = 0
    last_command_s = start
    while not stop.is_set():
        if core.peer_layout_differs:
            report.peer_fingerprint = core.peer_fingerprint
            break
        if slot > 0:
            if core.pending_command is not None:
                last_command_s = clock()
            elif not preroll and _peer_gone(settings, clock() - last_command_s):
                report.peer_lost = True
                break
            if preroll:
                if core.engaged_answer_pending:
                    report.engaged, preroll = True, False
                elif start + slot * period_s >= preroll_deadline:
                    preroll = False
                else:
                    core.discard_pending()
            if not preroll:
                core.advance()
                if probe is not None:
                    probe.after_advance(core)
                if core.finished:
                    break
        late_s = clock() - (start + slot * period_s)
        _publish(core, bus, packer, report, expect=False, outbox=None if preroll else outbox)
        if preroll:
            report.preroll_frames += 1
        else:
            lateness[core.index] = late_s
        slot += 1
        _receive_until(core, bus, clock, start + slot * period_s, outbox)
    measured = lateness[np.isfinite(lateness)]
    if measured.size:
        report.lateness_p50_s = float(np.percentile(measured, 50))
        report.lateness_p99_s = float(np.percentile(measured, 99))
        report.lateness_max_s = float(np.max(measured))
        report.late_periods = int(np.count_nonzero(
            measured > settings.late_threshold_periods * period_s))
    report.stopped_early = stop.is_set() and not core.finished
    return _finish(core, report, clock() - start)


def _peer_gone(settings: ServiceSettings, silent_s: float) -> bool:
    """No valid command for longer than the peer timeout (never, when it is 0)."""
    return settings.peer_timeout_s > 0.0 and silent_s >= settings.peer_timeout_s


def write_results(core: EmulatorCore, report: RunReport, out_dir: Path,
                  kpis: Mapping[str, float]) -> list[Path]:
    """Write ``kpis`` (computed by the caller from :meth:`EmulatorCore.series`), the
    true-state series and the run report; return the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    kpi_path = out_dir / KPI_FILE
    kpi_values = {key: _json_value(value) for key, value in kpis.items()}
    kpi_path.write_text(json.dumps(kpi_values, indent=2, allow_nan=False) + "\n")
    series = core.series()
    series_path = out_dir / SERIES_FILE
    matrix = np.column_stack([series[name] for name in series]) if series else np.empty((0, 0))
    np.savetxt(series_path, matrix, delimiter=",", header=",".join(series), comments="",
               fmt="%.17g")
    report_path = out_dir / REPORT_FILE
    report_path.write_text(json.dumps(report.to_json(), indent=2, allow_nan=False) + "\n")
    return [kpi_path, series_path, report_path]


# -- helpers --------------------------------------------------------------------------------


def _new_report(core: EmulatorCore, mode: str) -> RunReport:
    return RunReport(mode=mode, scenario=core.scenario.name, rate_hz=1.0 / core.period_s)


def _publish(core: EmulatorCore, bus: can.BusABC, packer: FramePacker, report: RunReport,
             expect: bool, outbox: _Outbox | None = None) -> int:
    """Send the sensor frame of the current state and, when sensor frames are authenticated,
    its SensorAuthentication frame (through the bus faults when ``outbox`` is given), and once
    a second our wire-layout fingerprint; return the sensor frame's E2E counter."""
    layout = core.layout_frame_due()
    if layout is not None:
        bus.send(packer.pack(layout))
    message = packer.pack(core.sensor_frame())
    authentication = core.authenticate_sensor(message.data)
    secured = None if authentication is None else packer.pack(authentication)
    counter = e2e.counter_of(message.data)
    if expect:
        core.expect_answer_to(counter)
    if outbox is None:
        bus.send(message)
        if secured is not None:
            bus.send(secured)
    else:
        outbox.schedule(core, message, secured)
        outbox.flush(bus)
    report.sensor_frames_sent += 1
    return counter


class _Outbox:
    """Real time: the sensor frame as the bus faults let it through, and the babbling node's
    frames, each sent when due (monotonic s of ``clock``)."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._queue = DeliveryQueue()

    def schedule(self, core: EmulatorCore, message: can.Message,
                 secured: can.Message | None = None) -> None:
        """The period's frames: ``FaultInjector.period_frames``, with the authentication frame
        ``secured`` right after each delivery of the sensor frame (none for babbling)."""
        faults = core.faults
        assert faults is not None
        frames: list[tuple[float, Delivery]] = []
        for delivery in faults.transmit(core.t_s, message.arbitration_id, bytes(message.data)):
            frames.append((delivery.delay_s, delivery))
            if secured is not None:
                frames.append((delivery.delay_s, Delivery(
                    delivery.delay_s, secured.arbitration_id, bytes(secured.data))))
        frames += [(at_s - core.t_s, delivery)
                   for at_s, delivery in faults.babble(core.t_s, core.t_s + core.period_s)]
        self._queue.push_period(self._clock(), frames)

    def next_due_s(self) -> float | None:
        return self._queue.next_due_s()

    def flush(self, bus: can.BusABC) -> None:
        for _, delivery in self._queue.pop_due(self._clock()):
            bus.send(can.Message(arbitration_id=delivery.arbitration_id, data=delivery.data,
                                 is_extended_id=False))


def _await_answer(core: EmulatorCore, bus: can.BusABC, clock: Clock,
                  timeout_s: float) -> ValveCommandFrame | None:
    """Receive until the expected answer arrives or ``timeout_s`` passes."""
    deadline = clock() + timeout_s
    while True:
        remaining = deadline - clock()
        if remaining <= 0.0:
            return None
        message = bus.recv(timeout=remaining)
        if message is None:
            return None
        if message.is_error_frame or message.is_remote_frame:
            continue
        answer = core.on_command_data(core.t_s, message.arbitration_id, message.data,
                                      is_extended_id=message.is_extended_id)
        if answer is not None:
            return answer


def _drain_until_quiet(core: EmulatorCore, bus: can.BusABC, clock: Clock, quiet_s: float,
                       deadline_s: float) -> None:
    """Feed received frames to the core until none came for ``quiet_s`` (or the deadline)."""
    while clock() < deadline_s:
        message = bus.recv(timeout=quiet_s)
        if message is None:
            return
        if not (message.is_error_frame or message.is_remote_frame):
            core.on_command_data(core.t_s, message.arbitration_id, message.data,
                                 is_extended_id=message.is_extended_id)


def _receive_until(core: EmulatorCore, bus: can.BusABC, clock: Clock, deadline_s: float,
                   outbox: _Outbox | None = None) -> None:
    """Feed every frame received before ``deadline_s`` (monotonic s) to the core; send the
    frames of ``outbox`` as they fall due."""
    while True:
        if outbox is not None:
            outbox.flush(bus)
        remaining = deadline_s - clock()
        if remaining <= 0.0:
            return
        due_s = outbox.next_due_s() if outbox is not None else None
        if due_s is not None:
            remaining = min(remaining, max(0.0, due_s - clock()))
        message = bus.recv(timeout=remaining)
        if message is None or message.is_error_frame or message.is_remote_frame:
            continue
        core.on_command_data(clock(), message.arbitration_id, message.data,
                             is_extended_id=message.is_extended_id)


def _drain(bus: can.BusABC, core: EmulatorCore) -> None:
    """Drop frames queued before the run (stale answers of an earlier run); a controller's
    wire-layout frame among them still counts."""
    for _ in range(100_000):
        message = bus.recv(timeout=0.0)
        if message is None:
            return
        spec = core.codec.spec_for_id(message.arbitration_id, message.is_extended_id)
        if spec is not None and spec.frame_type is ControllerLayoutFrame:
            core.on_command_data(core.t_s, message.arbitration_id, message.data)


def _finish(core: EmulatorCore, report: RunReport, wall_time_s: float) -> RunReport:
    report.periods = core.index
    report.applied_commands = core.applied_commands
    report.missed_periods = core.missed_periods
    report.closed_periods = core.closed_periods
    report.invalid_commands = core.invalid_commands
    report.unanswered_commands = core.unanswered_commands
    report.divergence_time_s = core.divergence_time_s
    report.divergence_reason = core.divergence_reason
    report.monitor = dataclasses.asdict(core.monitor_counts())
    report.faults = core.faults.counts() if core.faults is not None else {}
    report.wall_time_s = wall_time_s
    return report


def _json_value(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
