"""Recording: candump .log decoded by stock `cantools decode`; .blf read back by python-can;
epoch timestamps that keep the recorder's time to the microsecond through python-can's
``logconvert`` (log -> blf -> asc -> log)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import pytest

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    AdaptationFrame,
    ControllerSelection,
    DaemonState,
    FaultFlag,
    ReceiveDiagnosticsFrame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.can.recording import (
    FrameRecorder,
    RecordingBus,
    RecordingError,
    Sniffer,
    core_time,
    core_time_offset,
    epoch_offset_now,
)
from pneusus_hil.can.transport import TransportConfig, open_bus

FRAMES = [
    SensorFrame(0.01234, -0.05, 123456.0),
    ValveCommandFrame(2.5, ControllerSelection.PROPOSED, DaemonState.ACTIVE, sensor_counter=1),
    SupervisorRequest(True, ControllerSelection.PROPOSED),
    StatusFrame(DaemonState.ACTIVE, FaultFlag.VALVE_SATURATED, -0.00123, 0.05, 3),
    AdaptationFrame(-12.346, 0.5),
    ReceiveDiagnosticsFrame(1, 2, 3, 4, 5, 6, 7, 8),
]


EPOCH_OFFSET_S = 1_765_884_000
"""A whole second of 2025-12-16 (UTC), the recordings' epoch offset here."""


def record_traffic(codec: Codec, paths: list[Path]) -> list[can.Message]:
    """Send FRAMES over a virtual bus through a RecordingBus, receive them on a second one."""
    config = TransportConfig(interface="virtual", channel=f"record-{uuid.uuid4().hex}")
    sender_bus, receiver_bus = open_bus(config), open_bus(config)
    sent = []
    try:
        with FrameRecorder.open(paths, epoch_offset_s=EPOCH_OFFSET_S) as recorder:
            sender = RecordingBus(sender_bus, recorder)
            packer = FramePacker(codec)
            for index, frame in enumerate(FRAMES):
                message = packer.pack(frame)
                sender.send(message, t_s=100.0 + 0.002 * index)
                sent.append(message)
            receiver = RecordingBus(receiver_bus, FrameRecorder([]))
            for _ in FRAMES:
                assert receiver.recv(2.0) is not None
    finally:
        sender_bus.shutdown()
        receiver_bus.shutdown()
    return sent


def test_candump_log_decodes_with_stock_cantools(tmp_path: Path, codec: Codec, dbc_path: Path,
                                                 cantools_command: str) -> None:
    log = tmp_path / "session.log"
    record_traffic(codec, [log])
    lines = log.read_text().splitlines()
    assert len(lines) == len(FRAMES)
    assert lines[0].startswith(f"({EPOCH_OFFSET_S + 100}.000000) can0 100#")
    assert lines[0].endswith(" T")
    with log.open() as handle:
        result = subprocess.run([cantools_command, "decode", "--single-line", str(dbc_path)],
                                stdin=handle, capture_output=True, text=True, timeout=60,
                                check=False)
    assert result.returncode == 0, result.stderr
    decoded = result.stdout.splitlines()
    assert len(decoded) == len(FRAMES)
    expected = [
        "CornerSensor(SensorCrc: 0, SensorCounter: 1, SensorBodyHeight: 0.01234 m",
        "ValveCommand(", "SupervisorRequest(", "ControllerStatus(", "ControllerAdaptation(",
        "ReceiveDiagnostics(RxDiagTimeoutCount: 1, RxDiagCrcFailureCount: 2",
    ]
    for line, text in zip(decoded, expected, strict=True):
        assert " :: " in line
        assert text.split("SensorCrc")[0] in line
    assert "SensorBellowPressure: 123456 Pa" in decoded[0]
    assert "CommandValveVoltage: 2.5 V" in decoded[1]
    assert "CommandController: proposed" in decoded[1]
    assert "CommandDaemonState: ACTIVE" in decoded[1]
    assert "RequestEnable: enable" in decoded[2]
    assert "StatusTrackingError: -0.00123" in decoded[3]
    assert "AdaptationNussbaumGain: -12.346" in decoded[4]


def test_blf_and_log_read_back_with_python_can(tmp_path: Path, codec: Codec) -> None:
    paths = [tmp_path / "session.blf", tmp_path / "nested" / "session.log"]
    sent = record_traffic(codec, paths)
    for path in paths:
        read = list(can.LogReader(path))
        assert [bytes(m.data) for m in read] == [bytes(m.data) for m in sent]
        assert [m.arbitration_id for m in read] == [m.arbitration_id for m in sent]
        assert [codec.decode_message(m) for m in read] == [codec.decode_message(m) for m in sent]
        # Both keep the epoch time: candump as text, BLF as a calendar start plus offsets.
        assert read[1].timestamp - read[0].timestamp == pytest.approx(0.002, abs=1e-6)
        assert [core_time(m.timestamp, EPOCH_OFFSET_S) for m in read] == [
            round(100.0 + 0.002 * index, 6) for index in range(len(FRAMES))]


def test_sniffer_records_a_bus_nobody_else_reads(tmp_path: Path, codec: Codec) -> None:
    config = TransportConfig(interface="virtual", channel=f"sniff-{uuid.uuid4().hex}")
    sender, listened = open_bus(config), open_bus(config)
    log = tmp_path / "sniffed.log"
    recorder = FrameRecorder.open([log])
    sniffer = Sniffer(listened, recorder)
    try:
        packer = FramePacker(codec)
        for frame in FRAMES:
            sender.send(packer.pack(frame))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and recorder.frame_count < len(FRAMES):
            time.sleep(0.005)  # the notifier thread writes asynchronously; bounded wait
    finally:
        sniffer.stop()
        sender.shutdown()
        listened.shutdown()
    assert len(list(can.LogReader(log))) == len(FRAMES)


def test_unsupported_suffix_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"session\.txt: the suffix must be one of .log, .blf"):
        FrameRecorder.open([tmp_path / "ok.log", tmp_path / "session.txt"])


# --- epoch timestamps through stock tools -------------------------------------------------

def _recorded_times(count: int, period_s: float, jitter: bool) -> list[float]:
    """Core times as the daemon passes them: frame time in lock-step (accumulated periods, from
    0), or monotonic time with microsecond jitter in real time (from a few ms)."""
    times, t_s = [], 0.0 if not jitter else 0.000137
    for index in range(count):
        times.append(t_s)
        t_s += period_s + (1e-6 * ((index * 7919) % 501) if jitter else 0.0)
    return times


def _record(path: Path, codec: Codec, times: list[float], offset_s: int) -> None:
    packer = FramePacker(codec)
    with FrameRecorder.open([path], epoch_offset_s=offset_s) as recorder:
        for index, t_s in enumerate(times):
            message = packer.pack(SensorFrame(1e-4 * (index % 50), 0.0, 1000.0), t_s)
            message.is_rx = index % 2 == 0
            recorder.record(message, t_s)


def logconvert(source: Path, target: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``python -m can.logconvert SOURCE TARGET``, python-can's stock converter, in process."""
    import can.logconvert

    with monkeypatch.context() as patch:
        patch.setattr(sys, "argv", ["can.logconvert", str(source), str(target)])
        can.logconvert.main()


def _microseconds(timestamps: list[float]) -> list[int]:
    return [round(timestamp * 1e6) for timestamp in timestamps]


@pytest.mark.parametrize("jitter", [False, True], ids=["lockstep", "realtime"])
def test_logconvert_log_blf_asc_log_keeps_every_timestamp_to_the_microsecond(
        tmp_path: Path, codec: Codec, jitter: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    times = _recorded_times(3000, 0.002, jitter)  # 6 s: frames in several whole seconds
    offset_s = epoch_offset_now()
    original = tmp_path / "bus.log"
    _record(original, codec, times, offset_s)
    first_line = original.read_text().split("\n", 1)[0]
    assert first_line.startswith(f"({offset_s}.")  # an epoch timestamp, not (0.000...)
    blf, asc, back = tmp_path / "bus.blf", tmp_path / "bus.asc", tmp_path / "back.log"
    logconvert(original, blf, monkeypatch)
    logconvert(blf, asc, monkeypatch)
    logconvert(asc, back, monkeypatch)
    recorded = [m.timestamp for m in can.LogReader(original)]
    assert _microseconds(recorded) == _microseconds([offset_s + round(t, 6) for t in times])
    # BLF keeps the absolute time: every frame to the microsecond, the core's time exactly.
    from_blf = [m.timestamp for m in can.LogReader(blf)]
    assert _microseconds(from_blf) == _microseconds(recorded)
    assert core_time_offset(from_blf[0]) == offset_s
    assert [core_time(t, offset_s) for t in from_blf] == [round(t, 6) for t in times]
    # ASC keeps the date of the first frame (to the millisecond, local time) and every time
    # relative to it to the microsecond; python-can's reader starts at 0.0 by default.
    start = can.io.ASCReader(str(asc), relative_timestamp=False)
    absolute = [m.timestamp for m in start]
    first_ms = math.floor(recorded[0] * 1e3) / 1e3
    assert _microseconds([t - absolute[0] for t in absolute]) == _microseconds(
        [t - recorded[0] for t in recorded])
    assert abs(absolute[0] - first_ms) < 1e-6
    # And back in a candump log: the timing of every frame to the microsecond.
    final = [m.timestamp for m in can.LogReader(back)]
    assert len(final) == len(times)
    assert _microseconds([t - final[0] for t in final]) == _microseconds(
        [t - recorded[0] for t in recorded])
    if not jitter:  # lock-step starts at core time 0: the converted log is the core's time
        assert [core_time(t, core_time_offset(final[0])) for t in final] == [
            round(t, 6) for t in times]


def test_a_recording_from_time_zero_has_offset_zero() -> None:
    assert core_time_offset(0.0) == 0 and core_time_offset(0.002) == 0
    assert core_time(0.002, 0) == 0.002
    assert core_time_offset(1_765_884_000.0001) == 1_765_884_000
    assert core_time(1_765_884_000.002, 1_765_884_000) == 0.002
