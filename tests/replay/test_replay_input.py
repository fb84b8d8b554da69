"""``pneusus-hil replay`` on logs that cannot be trusted: one line and exit code 2 instead of a
traceback, a pass (exit 0) or a false divergence (issue "A daemon that never dies ACTIVE",
items 7 and 9). The logs are recorded here from a daemon core, in milliseconds."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import SensorFrame
from pneusus_hil.daemon.config import DaemonConfig
from pneusus_hil.daemon.core import DaemonCore
from pneusus_hil.daemon.service import core_settings_from
from tests.cli.conftest import run_in_process
from tests.cli.test_input_hygiene import one_line

PERIODS = 30


def record_log(path: Path, periods: int = PERIODS) -> Path:
    """A lock-step log as the daemon records it (each sensor frame R, then the frames the core
    answers T, at the frame's time), of a fresh core with the built-in configuration."""
    config = DaemonConfig()
    codec = Codec.from_dbc()
    core = DaemonCore(core_settings_from(config), codec, None)
    sensors, answers = FramePacker(codec), FramePacker(codec)
    writer = can.Logger(str(path))
    try:
        for k in range(periods):
            t_s = k * config.daemon.period_s
            message = sensors.pack(SensorFrame(1e-3 * math.sin(k), 0.0, 0.0), t_s)
            message.is_rx = True
            writer.on_message_received(message)
            for frame in core.iterate(t_s, message):
                answer = answers.pack(frame, t_s)
                answer.is_rx = False
                writer.on_message_received(answer)
    finally:
        writer.stop()
    return path


@pytest.fixture
def log(tmp_path: Path) -> Path:
    return record_log(tmp_path / "bus.log")


def test_the_recorded_log_itself_replays_exactly(
        log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The reference for the cases below: the whole log passes."""
    completed = run_in_process(capsys, "replay", str(log))
    assert completed.returncode == 0, completed.stdout + completed.stderr
    assert f"commands: {PERIODS} recorded, {PERIODS} replayed, {PERIODS} compared" in (
        completed.stdout)


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_an_empty_log_is_one_line(suffix: str, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    completed = run_in_process(capsys, "replay", str(path))
    assert one_line(completed).endswith(f"cannot replay {path}: the log is empty (no frames)")


def test_a_log_of_blank_lines_is_one_line(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "blank.log"
    path.write_text("\n\n")
    one_line(run_in_process(capsys, "replay", str(path)), "the log holds no frames")


def test_a_log_without_commands_is_one_line(log: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sensors-only.log"
    path.write_text("".join(line for line in log.read_text().splitlines(keepends=True)
                            if line.endswith(" R\n")))
    one_line(run_in_process(capsys, "replay", str(path)),
             "holds no recorded valve commands (ValveCommand, 0x110, sent), nothing to compare")


@pytest.mark.parametrize("cut", [0.5, 0.25, 0.9])
def test_a_log_cut_inside_a_line_is_one_line(cut: float, log: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    content = log.read_bytes()
    position = int(cut * len(content))
    if content[position - 1:position] == b"\n":
        position -= 3
    path = tmp_path / "cut.log"
    path.write_bytes(content[:position])
    one_line(run_in_process(capsys, "replay", str(path)), "is incomplete (no line end): the log "
             "was cut off while it was written")


def test_a_log_cut_after_a_received_frame_is_not_a_divergence(
        log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = log.read_text().splitlines(keepends=True)
    last_received = max(i for i, line in enumerate(lines) if line.endswith(" R\n"))
    path = tmp_path / "cut.log"
    path.write_text("".join(lines[:last_received + 1]))
    completed = run_in_process(capsys, "replay", str(path))
    assert completed.returncode == 0, completed.stdout
    assert f"{PERIODS - 1} recorded, {PERIODS - 1} replayed, {PERIODS - 1} compared" in (
        completed.stdout)
    assert "after a received frame without its recorded answer: the 1 replayed command(s) of " \
           "that last iteration are not compared" in completed.stdout


def test_a_changed_command_in_the_last_iteration_is_still_a_divergence(
        log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The end-of-log rule does not hide a real difference: the last answer is there."""
    lines = log.read_text().splitlines(keepends=True)
    last_command = max(i for i, line in enumerate(lines) if " 110#" in line)
    stamp, channel, frame, direction = lines[last_command].split()
    identifier, data = frame.split("#")
    lines[last_command] = f"{stamp} {channel} {identifier}#{data[:4]}FFFF{data[8:]} {direction}\n"
    path = tmp_path / "changed.log"
    path.write_text("".join(lines))
    completed = run_in_process(capsys, "replay", str(path))
    assert completed.returncode == 1 and "result: DIVERGED" in completed.stdout


def test_a_line_that_is_not_a_frame_is_one_line(log: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    lines = log.read_text().splitlines(keepends=True)
    lines.insert(5, "(0.010000) vcan0 110#12345 T\n")  # an odd number of hex digits
    path = tmp_path / "odd.log"
    path.write_text("".join(lines))
    one_line(run_in_process(capsys, "replay", str(path)),
             "line 6 is not a candump frame ('(0.010000) vcan0 110#12345 T')")


@pytest.mark.parametrize("content", [b"\x00" * 1000, b"LOGG" + bytes(40), b"\xff" * 100])
def test_a_garbage_blf_is_one_line(content: bytes, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "garbage.blf"
    path.write_bytes(content)
    one_line(run_in_process(capsys, "replay", str(path)), f"cannot replay {path}: not a BLF "
             "file (no BLF file header)")


def _blf_of(log: Path, path: Path) -> Path:
    writer = can.Logger(str(path))
    for message in can.LogReader(str(log)):
        writer.on_message_received(message)
    writer.stop()
    return path


def test_a_blf_replays(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    completed = run_in_process(capsys, "replay", str(_blf_of(log, tmp_path / "bus.blf")))
    assert completed.returncode == 0, completed.stdout + completed.stderr


def test_a_truncated_blf_is_one_line(log: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Before: half a BLF replayed its first half and passed."""
    content = _blf_of(log, tmp_path / "bus.blf").read_bytes()
    path = tmp_path / "half.blf"
    path.write_bytes(content[: len(content) // 2])
    one_line(run_in_process(capsys, "replay", str(path)), f"the file has {len(content) // 2} "
             f"bytes, its header says {len(content)}: truncated")


def test_a_blf_with_garbage_objects_is_one_line(log: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A header of the right size, then objects that are not BLF objects."""
    content = bytearray(_blf_of(log, tmp_path / "bus.blf").read_bytes())
    content[200:260] = b"\xa5" * 60
    path = tmp_path / "garbled.blf"
    path.write_bytes(bytes(content))
    one_line(run_in_process(capsys, "replay", str(path)), f"cannot read {path}: ")
