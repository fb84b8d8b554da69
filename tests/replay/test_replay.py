"""``pneusus-hil replay``: the demo's own bus log reproduces its commands exactly; a log with
one modified sensor frame is reported with its first divergence."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.can.recording import core_time, core_time_offset
from pneusus_hil.cli import main
from pneusus_hil.daemon.config import DaemonConfig, load_daemon_config
from pneusus_hil.replay import ReplayError, replay_log
from tests.can.test_recording import logconvert
from tests.telemetry.demo_run import DemoRun, shared_demo

pytestmark = pytest.mark.slow  # one demo: broker, emulator and daemon as processes

SENSOR_ID = 0x100
MODIFIED_SENSOR_FRAME = 300
"""The modified logs change the first received sensor frame from this one on (well after the
engagement) whose command is not saturated."""
UNSATURATED_V = 8.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    return shared_demo(tmp_path_factory)


@pytest.fixture(scope="module")
def config(demo: DemoRun) -> DaemonConfig:
    return load_daemon_config(demo.out_dir / "daemon.toml")


def _modified_log(source: Path, target: Path, change: str) -> tuple[float, int]:
    """Copy the candump log, changing the N-th received sensor frame; return its core time and
    the number of recorded commands before it."""
    codec = Codec.from_dbc()
    lines = source.read_text().splitlines(keepends=True)
    offset_s = core_time_offset(float(lines[0].split()[0].strip("()")))
    sensors = commands = 0
    for number, line in enumerate(lines):
        stamp, channel, frame, direction = line.split()
        identifier, data = frame.split("#")
        if int(identifier, 16) == 0x110 and direction == "T":
            commands += 1
        if int(identifier, 16) != SENSOR_ID or direction != "R":
            continue
        if sensors >= MODIFIED_SENSOR_FRAME and _unsaturated_answer(codec, lines[number + 1]):
            payload = bytes.fromhex(data)
            if change == "value":  # a plausible, valid frame: 0.5 mm more body height
                sample = codec.decode(SENSOR_ID, payload)
                assert isinstance(sample, SensorFrame)
                payload = codec.encode(SensorFrame(sample.body_height_m + 5e-4,
                                                   sample.wheel_height_m,
                                                   sample.bellow_pressure_pa, sample.counter))
            else:  # a corrupted frame: the receive monitor rejects it (CRC)
                payload = bytes([payload[0] ^ 0xFF]) + payload[1:]
            lines[number] = f"{stamp} {channel} {identifier}#{payload.hex().upper()} R\n"
            target.write_text("".join(lines))
            return core_time(float(stamp.strip("()")), offset_s), commands
        sensors += 1
    raise AssertionError("the log has too few sensor frames")


def _unsaturated_answer(codec: Codec, line: str) -> bool:
    """The line is the command answering the frame before it, and it is not saturated (a
    saturated command would hide a small change of its input)."""
    _, _, frame, direction = line.split()
    identifier, data = frame.split("#")
    if int(identifier, 16) != 0x110 or direction != "T":
        return False
    command = codec.decode(0x110, bytes.fromhex(data))
    assert isinstance(command, ValveCommandFrame)
    return abs(command.valve_voltage_v) < UNSATURATED_V


def test_replaying_the_demo_log_reproduces_every_command_exactly(
        demo: DemoRun, config: DaemonConfig) -> None:
    result = replay_log(demo.log, config)
    assert result.within_tolerance, "\n".join(result.report_lines())
    assert result.max_abs_difference_v == 0.0
    assert result.recorded_commands == result.replayed_commands == result.compared_commands
    assert result.compared_commands > 500
    assert result.first_divergence is None


def test_the_cli_exits_0_and_finds_the_configuration_beside_the_log(
        demo: DemoRun, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(demo.log), "--tolerance-v", "0"]) == 0
    output = capsys.readouterr().out
    assert "every command within 0 V" in output
    assert f"configuration: {demo.out_dir / 'daemon.toml'}" in output


def test_a_blf_copy_of_the_log_replays_exactly(demo: DemoRun, config: DaemonConfig,
                                                tmp_path: Path) -> None:
    blf = tmp_path / "bus.blf"
    with can.Logger(str(blf)) as writer:
        for message in can.LogReader(str(demo.log)):
            writer.on_message_received(message)
    result = replay_log(blf, config)
    assert result.within_tolerance and result.max_abs_difference_v == 0.0


def test_the_demo_log_has_epoch_timestamps_and_replays_after_logconvert(
        demo: DemoRun, config: DaemonConfig, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The log shows the day it was recorded; python-can's logconvert log -> blf -> asc -> log
    keeps it replayable bit for bit. Lock-step starts at core time 0 (or one period, when the
    first sensor frame is already waiting), and python-can's ASC reader starts the converted
    log at 0.0: its times are the core's, or shifted by one period, which the core does not
    notice (it uses time differences only)."""
    first = float(demo.log.read_text().split()[0].strip("()"))
    assert first > 1.7e9  # 2023 or later
    assert first - int(first) <= 1.0 / 500 + 1e-6  # the first frame at core time 0 or 2 ms
    current = demo.log
    for suffix in (".blf", ".asc", ".log"):
        converted = tmp_path / f"converted{suffix}"
        logconvert(current, converted, monkeypatch)
        current = converted
    result = replay_log(current, config)
    assert result.within_tolerance and result.max_abs_difference_v == 0.0, (
        "\n".join(result.report_lines()))
    assert result.compared_commands == replay_log(demo.log, config).compared_commands


def test_one_modified_sensor_frame_is_the_first_divergence(
        demo: DemoRun, config: DaemonConfig, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    modified = tmp_path / "bus.log"
    time_s, commands_before = _modified_log(demo.log, modified, "value")
    (tmp_path / "daemon.toml").write_text((demo.out_dir / "daemon.toml").read_text())
    result = replay_log(modified, config)
    assert not result.within_tolerance
    first = result.first_divergence
    assert first is not None
    assert first.index == commands_before
    assert first.time_s == pytest.approx(time_s, abs=1e-9)
    assert first.recorded is not None and first.replayed is not None
    assert first.difference_v > 0.001
    assert main(["replay", str(modified)]) == 1
    output = capsys.readouterr().out
    assert f"first divergence: command {commands_before} at {time_s:.6f} s" in output
    assert "result: DIVERGED" in output


def test_a_corrupted_sensor_frame_leaves_its_command_missing(
        demo: DemoRun, config: DaemonConfig, tmp_path: Path) -> None:
    modified = tmp_path / "corrupted.log"
    time_s, commands_before = _modified_log(demo.log, modified, "crc")
    result = replay_log(modified, config)
    first = result.first_divergence
    assert first is not None and first.index == commands_before
    assert first.time_s == pytest.approx(time_s, abs=1e-9)
    assert isinstance(first.recorded, ValveCommandFrame) and first.replayed is None
    assert result.missing_in_replay >= 1


def test_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ReplayError, match="suffix"):
        replay_log(tmp_path / "bus.asc", DaemonConfig())
    assert main(["replay", str(tmp_path / "missing.log")]) == 2
    assert main(["replay", str(tmp_path / "missing.log"), "--tolerance-v", "-1"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 2 and all(line.startswith("pneusus-hil: error:") for line in errors)
