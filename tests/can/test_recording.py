"""Recording: candump .log decoded by stock `cantools decode`; .blf read back by python-can."""

from __future__ import annotations

import subprocess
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
from pneusus_hil.can.recording import FrameRecorder, RecordingBus, RecordingError, Sniffer
from pneusus_hil.can.transport import TransportConfig, open_bus

FRAMES = [
    SensorFrame(0.01234, -0.05, 123456.0),
    ValveCommandFrame(2.5, ControllerSelection.PROPOSED, DaemonState.ACTIVE, sensor_counter=1),
    SupervisorRequest(True, ControllerSelection.PROPOSED),
    StatusFrame(DaemonState.ACTIVE, FaultFlag.VALVE_SATURATED, -0.00123, 0.05, 3),
    AdaptationFrame(-12.346, 0.5),
    ReceiveDiagnosticsFrame(1, 2, 3, 4, 5, 6, 7, 8),
]


def record_traffic(codec: Codec, paths: list[Path]) -> list[can.Message]:
    """Send FRAMES over a virtual bus through a RecordingBus, receive them on a second one."""
    config = TransportConfig(interface="virtual", channel=f"record-{uuid.uuid4().hex}")
    sender_bus, receiver_bus = open_bus(config), open_bus(config)
    sent = []
    try:
        with FrameRecorder.open(paths) as recorder:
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
    assert lines[0].startswith("(100.000000) can0 100#") and lines[0].endswith(" T")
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
        # candump keeps the absolute monotonic time; BLF (a calendar start date plus offsets)
        # keeps the spacing.
        assert read[1].timestamp - read[0].timestamp == pytest.approx(0.002, abs=1e-6)
    assert next(iter(can.LogReader(paths[1]))).timestamp == pytest.approx(100.0)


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
