"""Process replay: a recorded bus log through a fresh daemon core, commands diffed.

The daemon records every frame it receives (``R``) and sends (``T``) with the time its core saw
(frame time in lock-step, monotonic time in real time), one time per loop iteration. Replay
rebuilds those iterations from the log, in order:

* a received frame at t starts an iteration: ``iterate(t, frame)``, as the loop does;
* a sent frame at a time that differs from the current iteration's is a watchdog or status
  iteration without a received frame: ``iterate(t)``;
* the sent ValveCommand frames of an iteration are the recorded commands; the replayed core's
  commands of the same iteration are paired with them in order;
* a daemon that stopped in order sent a last 0 V SAFE command (``DaemonCore.fail_safe``) after
  its last iteration: when the log's last iteration holds one command more than the replay and
  it is a 0 V SAFE command, the replayed core stops the same way and the two are compared.

The log's timestamps are epoch seconds (:mod:`pneusus_hil.can.recording`): the core's time of a
frame is its timestamp minus the recording's epoch offset, the whole second at or below the
first frame's timestamp, to the microsecond (a log recorded from time 0, as before, has offset
0). So decoder, receive monitor, estimator, state machine, controller and safety gate run on the
recorded inputs at the recorded times. A lock-step log reproduces its commands exactly (to the
1 mV wire step, i.e. bit for bit); a real-time log can differ where the daemon ran iterations
that sent nothing (they are not in the log). A replayed command is compared as it would be on
the wire (quantised), and differs when its voltage differs by more than the tolerance, its
state or its sensor counter differs, or it is missing on either side.

With supervisor-request authentication (``[security] key_path``) requests are verified from
freshness 0; the freshness file is neither read nor written.

A log that cannot be trusted is refused with one line (:class:`ReplayError`, exit code 2)
instead of being reported as a pass or a divergence: an empty log, one without recorded valve
commands (nothing to compare with), a candump ``.log`` whose last line has no line end (cut
off while written) or with a line that is not a candump frame, a ``.blf`` that is not BLF or
whose size differs from the one in its header (truncated, or never closed by its writer). A
log that ends after a received frame whose answer it does not hold (the recording stopped
inside a loop iteration) is replayed; the commands of that last iteration are not compared,
and a note says so.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import can
from can.io.blf import FILE_HEADER_STRUCT, BLFParseError

from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec, CodecError
from pneusus_hil.can.frames import DaemonState, Frame, ValveCommandFrame
from pneusus_hil.can.recording import LOG_SUFFIXES, core_time, core_time_offset
from pneusus_hil.daemon.config import DaemonConfig
from pneusus_hil.daemon.core import DaemonCore
from pneusus_hil.errors import PneususError

DEFAULT_TOLERANCE_V = 0.001


_CANDUMP_LINE = re.compile(
    rb"\(\d+(?:\.\d+)?\) \S+ "                          # (timestamp) channel
    rb"(?:[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#"                # standard or extended identifier
    rb"(?:R\d?|#[0-9A-Fa-f](?:[0-9A-Fa-f]{2})*|(?:[0-9A-Fa-f]{2})*)"  # remote, FD or data
    rb"(?: [RTrt])?\s*"                                   # direction
)
"""One frame line as python-can's candump writer (and ``candump -l``) writes it."""
_BLF_FILE_SIZE_OFFSET = 16
"""Offset of the 64-bit file size in a BLF file header (after signature, header size,
application and version bytes)."""


class ReplayError(PneususError):
    """The log cannot be replayed (missing, unsupported suffix, unreadable, empty, truncated,
    nothing to compare)."""


@dataclass(frozen=True)
class CommandDifference:
    """One recorded command against its replayed counterpart (``None``: there is none)."""

    index: int
    """Position among the recorded commands (0-based); for an extra replayed command, the
    number of recorded commands before it."""
    time_s: float
    recorded: ValveCommandFrame | None
    replayed: ValveCommandFrame | None

    @property
    def difference_v(self) -> float:
        """|replayed - recorded| in V (inf when one side is missing)."""
        if self.recorded is None or self.replayed is None:
            return math.inf
        return abs(self.replayed.valve_voltage_v - self.recorded.valve_voltage_v)

    def describe(self) -> str:
        """``recorded 1.234 V ACTIVE #5, replayed 1.240 V ACTIVE #5``."""
        return f"recorded {_describe(self.recorded)}, replayed {_describe(self.replayed)}"


@dataclass
class ReplayResult:
    """What the replay found (counts; voltages in V, times in s)."""

    log_path: Path
    tolerance_v: float
    frames_read: int = 0
    iterations: int = 0
    recorded_commands: int = 0
    replayed_commands: int = 0
    compared_commands: int = 0
    differing_commands: int = 0
    missing_in_replay: int = 0
    extra_in_replay: int = 0
    undecodable_recorded: int = 0
    max_abs_difference_v: float = 0.0
    first_divergence: CommandDifference | None = None
    worst: CommandDifference | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def within_tolerance(self) -> bool:
        """No command differs and none is missing or extra."""
        return (self.differing_commands == 0 and self.missing_in_replay == 0
                and self.extra_in_replay == 0 and self.undecodable_recorded == 0)

    def report_lines(self) -> list[str]:
        """The readable report."""
        lines = [
            f"replay of {self.log_path}: {self.frames_read} frames, {self.iterations} loop "
            f"iterations",
            f"commands: {self.recorded_commands} recorded, {self.replayed_commands} replayed, "
            f"{self.compared_commands} compared; {self.differing_commands} beyond "
            f"{self.tolerance_v:g} V, {self.missing_in_replay} missing in the replay, "
            f"{self.extra_in_replay} extra in the replay, {self.undecodable_recorded} recorded "
            "commands undecodable",
            f"max |replayed - recorded|: {self.max_abs_difference_v:.6g} V"
            + (f" (command {self.worst.index} at {self.worst.time_s:.6f} s)"
               if self.worst is not None and self.max_abs_difference_v > 0 else ""),
        ]
        lines += self.notes
        first = self.first_divergence
        if first is None:
            lines.append(f"result: every command within {self.tolerance_v:g} V")
        else:
            lines.append(f"first divergence: command {first.index} at {first.time_s:.6f} s: "
                         f"{first.describe()}")
            lines.append("result: DIVERGED")
        return lines


def replay_log(log_path: str | Path, config: DaemonConfig,
               tolerance_v: float = DEFAULT_TOLERANCE_V) -> ReplayResult:
    """Replay ``log_path`` (candump ``.log`` or ``.blf``) through a core built from ``config``."""
    path = Path(log_path)
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise ReplayError(f"cannot replay {path}: the suffix must be one of "
                          f"{', '.join(LOG_SUFFIXES)}")
    if not path.is_file():
        raise ReplayError(f"cannot replay {path}: no such file")
    if path.stat().st_size == 0:
        raise ReplayError(f"cannot replay {path}: the log is empty (no frames)")
    if path.suffix.lower() == ".blf":
        _check_blf(path)
    else:
        _check_candump(path)
    codec = Codec.from_dbc(config.daemon.dbc_path or DEFAULT_DBC_PATH)
    core = _fresh_core(config, codec)
    replay = _Replay(core, codec, ReplayResult(path, tolerance_v))
    try:
        replay.run(can.LogReader(str(path)))
    except (OSError, ValueError, EOFError, struct.error, zlib.error, BLFParseError) as error:
        reason = " ".join(str(error).split()) or type(error).__name__
        raise ReplayError(f"cannot read {path}: {reason}") from None
    result = replay.result
    if result.frames_read == 0:
        raise ReplayError(f"cannot replay {path}: the log holds no frames")
    if result.recorded_commands == 0:
        raise ReplayError(f"cannot replay {path}: the log holds no recorded valve commands "
                          f"(ValveCommand, 0x{replay.command_id:X}, sent), nothing to compare "
                          "with (the daemon records its commands as T frames)")
    return result


def _check_candump(path: Path) -> None:
    """Raise when a candump log was cut off while written (its last line has no line end) or
    holds a line that is not a frame."""
    with path.open("rb") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.endswith(b"\n"):
                raise ReplayError(f"cannot replay {path}: its last line ({number}) is "
                                  "incomplete (no line end): the log was cut off while it was "
                                  "written")
            if line.strip() and not _CANDUMP_LINE.fullmatch(line):
                shown = line.decode("ascii", "replace").strip()[:80]
                raise ReplayError(f"cannot replay {path}: line {number} is not a candump frame "
                                  f"({shown!r})")


def _check_blf(path: Path) -> None:
    """Raise when a ``.blf`` is not BLF or its size differs from the one in its header."""
    size = path.stat().st_size
    header_size = FILE_HEADER_STRUCT.size
    with path.open("rb") as handle:
        header = handle.read(header_size)
    if len(header) < header_size or not header.startswith(b"LOGG"):
        raise ReplayError(f"cannot replay {path}: not a BLF file (no BLF file header)")
    (recorded_size,) = struct.unpack_from("<Q", header, _BLF_FILE_SIZE_OFFSET)
    if recorded_size != size:
        state = ("truncated" if recorded_size > size
                 else "not closed by its writer, or changed after")
        raise ReplayError(f"cannot replay {path}: the file has {size} bytes, its header says "
                          f"{recorded_size}: {state}")


def _fresh_core(config: DaemonConfig, codec: Codec) -> DaemonCore:
    from pneusus_hil.daemon.service import core_settings_from

    verifier = None
    if config.security.key_path is not None:
        from pneusus_hil.can.secoc import RequestVerifier
        from pneusus_hil.daemon.authentication import load_key

        verifier = RequestVerifier(codec, load_key(config.security.key_path, config.source), 0,
                                   config.security.verify_attempts)
    return DaemonCore(core_settings_from(config), codec, verifier)


class _Replay:
    """Rebuilds the loop iterations of a log and pairs their commands."""

    def __init__(self, core: DaemonCore, codec: Codec, result: ReplayResult) -> None:
        self.core = core
        self.codec = codec
        self.result = result
        self.command_id = codec.spec(ValveCommandFrame).arbitration_id
        self._time_s: float | None = None
        self._recorded: list[ValveCommandFrame | None] = []
        self._replayed: list[ValveCommandFrame] = []
        self.offset_s: int | None = None
        """The recording's epoch offset (s): core time = timestamp - offset."""

    def run(self, messages: Iterable[can.Message]) -> None:
        for message in messages:
            self.result.frames_read += 1
            if self.offset_s is None:
                self.offset_s = core_time_offset(float(message.timestamp))
                if self.offset_s:
                    started = datetime.fromtimestamp(self.offset_s, tz=UTC)
                    self.result.notes.append(
                        f"recorded from {started:%Y-%m-%d %H:%M:%S} UTC: core time = timestamp "
                        f"- {self.offset_s} s")
            t_s = core_time(message.timestamp, self.offset_s)
            if message.is_rx:
                self._close_iteration()
                received = None if message.is_error_frame else message
                self._open_iteration(t_s, self.core.iterate(t_s, received))
                continue
            if self._time_s is None or t_s != self._time_s:
                self._close_iteration()
                self._open_iteration(t_s, self.core.iterate(t_s))
            if message.arbitration_id == self.command_id and not message.is_error_frame:
                self._recorded.append(self._decode(message))
        self._close_last_iteration()

    def _close_last_iteration(self) -> None:
        """The log may end with the daemon's final 0 V SAFE command (an orderly stop: the
        replayed core stops the same way), or stop inside its last iteration (after the
        received frame, before the answer was recorded: its replayed commands are then left
        out, with a note)."""
        if self._ends_with_a_stop():
            self._replayed += [frame for frame in self.core.fail_safe()
                               if isinstance(frame, ValveCommandFrame)]
        elif self._time_s is not None and not self._recorded and self._replayed:
            self.result.notes.append(
                f"the log ends at {self._time_s:.6f} s after a received frame without its "
                f"recorded answer: the {len(self._replayed)} replayed command(s) of that last "
                "iteration are not compared")
            self._time_s = None
            return
        self._close_iteration()

    def _ends_with_a_stop(self) -> bool:
        """The last iteration holds the daemon's final 0 V SAFE command (an orderly stop)."""
        if len(self._recorded) != len(self._replayed) + 1:
            return False
        last = self._recorded[-1]
        return (last is not None and last.valve_voltage_v == 0.0
                and last.daemon_state == DaemonState.SAFE)

    def _decode(self, message: can.Message) -> ValveCommandFrame | None:
        try:
            frame = self.codec.decode(message.arbitration_id, bytes(message.data))
        except CodecError:
            return None
        return frame if isinstance(frame, ValveCommandFrame) else None

    def _open_iteration(self, t_s: float, out: list[Frame]) -> None:
        self._time_s = t_s
        self.result.iterations += 1
        self._replayed = [frame for frame in out if isinstance(frame, ValveCommandFrame)]
        self._recorded = []

    def _close_iteration(self) -> None:
        if self._time_s is None:
            return
        result = self.result
        recorded, replayed = self._recorded, [self._wire(frame) for frame in self._replayed]
        result.replayed_commands += len(replayed)
        for position in range(max(len(recorded), len(replayed))):
            old = recorded[position] if position < len(recorded) else None
            new = replayed[position] if position < len(replayed) else None
            index = result.recorded_commands + min(position, len(recorded))
            if position < len(recorded) and old is None:
                result.undecodable_recorded += 1
                self._diverged(CommandDifference(index, self._time_s, None, new))
                continue
            difference = CommandDifference(index, self._time_s, old, new)
            if old is None:
                result.extra_in_replay += 1
            elif new is None:
                result.missing_in_replay += 1
            else:
                result.compared_commands += 1
                if difference.difference_v > result.max_abs_difference_v:
                    result.max_abs_difference_v = difference.difference_v
                    result.worst = difference
                if (difference.difference_v <= result.tolerance_v
                        and old.daemon_state == new.daemon_state
                        and old.sensor_counter == new.sensor_counter):
                    continue
                result.differing_commands += 1
            self._diverged(difference)
        result.recorded_commands += len(recorded)
        self._time_s = None

    def _diverged(self, difference: CommandDifference) -> None:
        if self.result.first_divergence is None:
            self.result.first_divergence = difference

    def _wire(self, frame: ValveCommandFrame) -> ValveCommandFrame:
        """The command as a receiver decodes it (the voltage on the 1 mV wire step)."""
        voltage = self.codec.quantize(ValveCommandFrame, "valve_voltage_v", frame.valve_voltage_v)
        return ValveCommandFrame(voltage, frame.controller, frame.daemon_state,
                                 frame.sensor_counter, frame.counter)


def _describe(frame: ValveCommandFrame | None) -> str:
    if frame is None:
        return "none"
    return (f"{frame.valve_voltage_v:.3f} V {frame.daemon_state.name} "
            f"(sensor counter {frame.sensor_counter})")
