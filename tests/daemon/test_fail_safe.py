"""The daemon never dies ACTIVE: every way out ends with a 0 V SAFE command, degraded modes keep
controlling, and each failure is one line.

In process: the daemon's loop (``run_daemon``) runs in a thread on python-can's virtual bus in
lock-step, driven by the emulator's own lock-step loop in the test thread, so the run is the
same frame exchange as the HIL bench; faults are injected into the daemon's I/O. Every wait is
bounded. Signals need a process of their own: see ``test_signals.py``.
"""

from __future__ import annotations

import errno
import itertools
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.service import ServiceSettings, run_lockstep
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import DaemonState, FaultFlag, ValveCommandFrame
from pneusus_hil.daemon import resilient_io, service
from pneusus_hil.daemon.config import daemon_config_from_mapping
from pneusus_hil.daemon.core import DaemonCore
from pneusus_hil.daemon.service import DaemonSummary, run_daemon
from pneusus_hil.sim.scenario import Scenario, paper_scenario, scenario_from_mapping

_channels = itertools.count()
CODEC = Codec.from_dbc()
COMMAND_ID = 0x110
STATUS_ID = 0x300
RATE_HZ = 500
DAEMON_THREAD = "daemon-under-test"


@dataclass
class Run:
    """A finished in-process run: the daemon's summary and every frame seen on the bus."""

    summary: DaemonSummary
    frames: list[can.Message]
    lines: list[str]

    def commands(self) -> list[ValveCommandFrame]:
        return [CODEC.decode(m.arbitration_id, bytes(m.data)) for m in self.frames
                if m.arbitration_id == COMMAND_ID]

    def last_status_flags(self) -> FaultFlag:
        status = [CODEC.decode(m.arbitration_id, bytes(m.data)) for m in self.frames
                  if m.arbitration_id == STATUS_ID]
        return status[-1].fault_flags


class _Listener(threading.Thread):
    """Records every frame on the channel until stopped."""

    def __init__(self, channel: str) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[can.Message] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            message = self.bus.recv(timeout=0.01)
            if message is not None:
                self.frames.append(message)
        self.bus.shutdown()


def _config(channel: str, tmp_path: Path, extra: str = "") -> object:
    import tomllib

    text = (f'[bus]\ninterface = "virtual"\nchannel = "{channel}"\n'
            f"[daemon]\nrate_hz = {RATE_HZ}\nauto_engage = true\n" + extra)
    return daemon_config_from_mapping(tomllib.loads(text), base=tmp_path)


def _run(tmp_path: Path, duration_s: float = 0.4, extra: str = "",
         stop_after_s: float | None = None, scenario: Scenario | None = None) -> Run:
    """The paper scenario (or ``scenario``) for ``duration_s`` s of plant time between the
    emulator's lock-step loop (this thread) and the daemon (a thread); then the daemon is
    stopped."""
    channel = f"fail-safe-{next(_channels)}"
    config = _config(channel, tmp_path, extra)
    listener = _Listener(channel)
    listener.start()
    stop = threading.Event()
    result: dict[str, DaemonSummary] = {}
    lines: list[str] = []
    daemon = threading.Thread(target=lambda: result.setdefault(
        "summary", run_daemon(config, stop=stop, lockstep=True)), daemon=True,
        name=DAEMON_THREAD)
    daemon.start()
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        core = EmulatorCore(scenario or paper_scenario(), 1.0 / RATE_HZ, CODEC,
                            duration_s=duration_s)
        run_lockstep(core, bus, ServiceSettings(command_timeout_s=0.5, preroll_timeout_s=10.0,
                                                peer_timeout_s=2.0))
    finally:
        stop.set()
        daemon.join(timeout=15.0)
        bus.shutdown()
        listener.stop.set()
        listener.join(timeout=5.0)
    assert not daemon.is_alive(), "the daemon did not stop"
    return Run(result["summary"], listener.frames, lines)


@pytest.fixture
def reports(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Every one-line report of the daemon."""
    lines: list[str] = []
    monkeypatch.setattr(service, "report_line", lines.append)
    yield lines


def _assert_ends_safe(run: Run) -> None:
    last = run.commands()[-1]
    assert last.valve_voltage_v == 0.0 and last.daemon_state == DaemonState.SAFE


pytestmark = pytest.mark.slow  # a daemon thread and a lock-step exchange of a few seconds


def test_an_orderly_stop_ends_with_a_0_v_safe_command(tmp_path: Path,
                                                      reports: list[str]) -> None:
    run = _run(tmp_path)
    assert run.summary.exit_code == 0 and not run.summary.failure
    assert any(c.daemon_state == DaemonState.ACTIVE for c in run.commands())
    _assert_ends_safe(run)
    assert reports == []


def test_an_unexpected_exception_in_the_loop_ends_safe_with_exit_1(
        tmp_path: Path, reports: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    calls = itertools.count()
    original = DaemonCore.iterate

    def failing(self: DaemonCore, t_s: float, message: object = None) -> list:
        if next(calls) == 150:
            raise RuntimeError("a bug in the loop")
        return original(self, t_s, message)

    monkeypatch.setattr(DaemonCore, "iterate", failing)
    run = _run(tmp_path)
    assert run.summary.exit_code == 1
    assert "internal failure: RuntimeError: a bug in the loop" in run.summary.failure
    assert "\n" not in run.summary.failure and "valve commanded to 0 V" in run.summary.failure
    _assert_ends_safe(run)
    assert run.last_status_flags() & FaultFlag.INTERNAL


def test_a_bus_whose_recv_raises_is_reopened_and_control_resumes(
        tmp_path: Path, reports: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    calls = itertools.count()
    original = can.interfaces.virtual.VirtualBus._recv_internal

    def flaky(self: can.BusABC, timeout: float | None) -> tuple:
        if threading.current_thread().name == DAEMON_THREAD and next(calls) == 200:
            raise ConnectionResetError(errno.ECONNRESET, "Connection reset by peer")
        return original(self, timeout)

    monkeypatch.setattr(can.interfaces.virtual.VirtualBus, "_recv_internal", flaky)
    monkeypatch.setattr(resilient_io, "FIRST_RETRY_S", 0.01)
    run = _run(tmp_path, duration_s=1.0)
    assert run.summary.exit_code == 0
    assert run.summary.reconnects == 1
    assert [line for line in reports if "lost" in line] == [
        next(line for line in reports if "lost" in line)]  # one line for the loss
    assert any("back after" in line for line in reports)
    states = [c.daemon_state for c in run.commands()]
    assert DaemonState.ACTIVE in states[states.index(DaemonState.SAFE):]  # engaged again
    _assert_ends_safe(run)


def test_a_full_disk_stops_the_recording_at_a_line_boundary_and_control_goes_on(
        tmp_path: Path, reports: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "bus.log"
    from pneusus_hil.can import recording

    calls = itertools.count()
    original = recording.FrameRecorder.record

    def filling(self: recording.FrameRecorder, message: can.Message,
                t_s: float | None = None) -> None:
        if next(calls) == 300:
            with log.open("ab") as handle:  # what a write cut by ENOSPC leaves behind
                handle.write(b"(0.600000) can0 110#9C22")
            raise OSError(errno.ENOSPC, "No space left on device")
        original(self, message, t_s)

    monkeypatch.setattr(recording.FrameRecorder, "record", filling)
    run = _run(tmp_path, extra=f'[log]\ncandump = "{log}"\n')
    assert run.summary.exit_code == 0
    (line,) = [line for line in reports if "recording stopped" in line]
    assert "No space left on device" in line and "keeps controlling" in line
    content = log.read_bytes()
    assert content.endswith(b"\n") and content.count(b"\n") >= 250
    assert all(row.endswith(" T") or row.endswith(" R") for row in content.decode().splitlines())
    commands = run.commands()
    assert sum(c.daemon_state == DaemonState.ACTIVE for c in commands) >= 150
    _assert_ends_safe(run)


def test_a_failing_telemetry_probe_turns_telemetry_off_not_the_daemon(
        tmp_path: Path, reports: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from pneusus_hil.telemetry import probes

    class BrokenProbe:
        def after_iteration(self, *arguments: object) -> None:
            raise OSError(errno.EPIPE, "Broken pipe")

        def close(self) -> object:
            class Report:
                def line(self) -> str:
                    return "telemetry: 0 rows written"

            return Report()

    monkeypatch.setattr(probes.DaemonProbe, "open", classmethod(lambda cls, *a: BrokenProbe()))
    run = _run(tmp_path)
    assert run.summary.exit_code == 0
    (line,) = [line for line in reports if "telemetry stopped" in line]
    assert "Broken pipe" in line
    assert any(c.daemon_state == DaemonState.ACTIVE for c in run.commands())
    _assert_ends_safe(run)


def test_a_paper_corner_daemon_on_a_real_corner_says_so_once(tmp_path: Path,
                                                             reports: list[str]) -> None:
    # The default [static_pressure] mode ("zero", the paper corner) on the physical corner: the
    # controllers take its static pressure for an error and vent (README, Deployment). The
    # daemon keeps running as configured but says what is wrong, once, as it starts.
    corner = scenario_from_mapping({
        "base": "iso8608-c", "duration_s": 0.3, "road": {"kind": "flat"},
        "mass": {"kind": "constant", "value_kg": 550.0}, "plant": {"model": "physical"},
    }, None, "flat physical corner")
    run = _run(tmp_path, duration_s=0.3, scenario=corner)
    warnings = [line for line in reports if "static_pressure.mode" in line]
    assert len(warnings) == 1 and warnings[0].startswith("warning: ")
    assert run.summary.static_pressure_warning in warnings[0]
    quiet = _run(tmp_path, duration_s=0.3)  # the paper corner: no warning
    assert quiet.summary.static_pressure_warning == ""
    assert len([line for line in reports if "static_pressure.mode" in line]) == 1
