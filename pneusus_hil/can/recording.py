"""Recording of any bus to candump ``.log`` and Vector ``.blf`` files with python-can's writers.

Two ways in:

* :class:`RecordingBus` wraps the bus a node already uses and records every frame it sends and
  receives (the node keeps calling ``send``/``recv``; nothing else reads the bus);
* :class:`Sniffer` reads a bus nobody else reads (a separate logger process on
  ``udp_multicast``, say) through a python-can ``Notifier`` thread.

The writers come from ``can.Logger`` (format by suffix). Every recorded frame is written with
one channel name (default ``can0``) so that stock tools such as ``cantools decode`` and
``candump``-style readers see one consistent interface.

**Timestamps are absolute (Unix epoch seconds) and carry the caller's time exactly.** A caller
that passes its own time ``t_s`` with each frame (the daemon: its core's time, frame time in
lock-step, monotonic time since start in real time) gets ``timestamp = epoch_offset_s +
round(t_s, 6)``, where ``epoch_offset_s`` is a whole second of the wall clock taken when the
recorder opened (:func:`epoch_offset_now`). So stock tools show real dates (can-utils
``log2asc`` writes one header, python-can's ASC and BLF writers the day of the run) and keep
the timing to the microsecond, and the caller's time comes back as ``timestamp - offset``
(:func:`core_time`), the offset being the whole second at or below the first frame's timestamp
(:func:`core_time_offset`). That holds while the first recorded frame lies in the caller's
first second, as the daemon's do: its first loop iteration sends its status frames at core
time 0 (lock-step) or within milliseconds of its start (real time). Why the first frame and no
header: a candump log has no header or comment line that python-can's reader (and so
``can.logconvert``) accepts, BLF keeps only the first frame's time (to the millisecond) and ASC
only a date, so the one thing every format and every conversion keeps is the first frame's
whole second. A log written before this (timestamps from 0 s) has offset 0. A conversion whose
reader starts the log at 0.0 (python-can's ASC reader by default) shifts every time by the first
frame's core time, 0 or one period in lock-step; the daemon's core uses time differences only,
so such a log still replays bit for bit (tested).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

import can

from pneusus_hil.errors import PneususError

LOG_SUFFIXES: tuple[str, ...] = (".log", ".blf")
"""candump text log and Vector binary logging format."""
TIMESTAMP_DECIMALS = 6
"""Recorded times are whole microseconds (a candump line's resolution)."""


def epoch_offset_now() -> int:
    """The whole second of the wall clock (Unix epoch) at or before now, in s."""
    return math.floor(time.time())


def core_time_offset(first_timestamp: float) -> int:
    """The epoch offset of a recording whose first frame has ``first_timestamp`` (s): its
    whole second (0 for a log recorded from time 0)."""
    return math.floor(first_timestamp)


def core_time(timestamp: float, offset_s: int) -> float:
    """The recorder's caller's time of a frame: ``timestamp - offset_s`` to the microsecond
    (exactly the value the caller passed, rounded to 1 us)."""
    return round(float(timestamp) - offset_s, TIMESTAMP_DECIMALS)


class RecordingError(PneususError, ValueError):
    """A recording path has an unsupported suffix."""


class FrameRecorder:
    """Writes every frame handed to :meth:`record` to each of its log files."""

    def __init__(self, writers: Iterable[can.io.generic.MessageWriter],
                 channel_name: str = "can0", paths: Iterable[Path] = (),
                 epoch_offset_s: int = 0) -> None:
        self._writers = tuple(writers)
        self._channel_name = channel_name
        self.paths = tuple(paths)
        """The files written (for :meth:`abandon`)."""
        self.frame_count = 0
        self.epoch_offset_s = int(epoch_offset_s)
        """Added to every time passed to :meth:`record` (whole seconds since the epoch)."""

    @classmethod
    def open(cls, paths: Iterable[str | Path], channel_name: str = "can0",
             epoch_offset_s: int | None = None) -> FrameRecorder:
        """Open one python-can writer per path (``.log`` or ``.blf``), parents created.

        ``epoch_offset_s``: whole epoch seconds added to the times passed to :meth:`record`
        (default: :func:`epoch_offset_now`; 0 records the times as they are)."""
        writers = []
        for path in map(Path, paths):
            if path.suffix.lower() not in LOG_SUFFIXES:
                for writer in writers:
                    writer.stop()
                raise RecordingError(
                    f"cannot record to {path}: the suffix must be one of {', '.join(LOG_SUFFIXES)}"
                )
            path.parent.mkdir(parents=True, exist_ok=True)
            writers.append(can.Logger(path))
        offset = epoch_offset_now() if epoch_offset_s is None else epoch_offset_s
        return cls(writers, channel_name, map(Path, paths), offset)

    def record(self, message: can.Message, t_s: float | None = None) -> None:
        """Write ``message``; with ``t_s`` (the caller's time in s) its timestamp is
        ``epoch_offset_s + t_s`` to the microsecond, else the message's own timestamp."""
        timestamp = message.timestamp if t_s is None else (
            self.epoch_offset_s + round(t_s, TIMESTAMP_DECIMALS))
        copy = can.Message(
            timestamp=timestamp,
            arbitration_id=message.arbitration_id,
            is_extended_id=message.is_extended_id,
            is_remote_frame=message.is_remote_frame,
            is_error_frame=message.is_error_frame,
            channel=self._channel_name,
            dlc=message.dlc,
            data=message.data,
            is_fd=message.is_fd,
            is_rx=message.is_rx,
            bitrate_switch=message.bitrate_switch,
            error_state_indicator=message.error_state_indicator,
        )
        for writer in self._writers:
            writer.on_message_received(copy)
        self.frame_count += 1

    def close(self) -> None:
        """Flush and close every file."""
        for writer in self._writers:
            writer.stop()

    def abandon(self) -> None:
        """After a failed write (a full disk): close every file without raising and cut each
        text log back to its last complete line, so no reader meets half a line."""
        for writer in self._writers:
            with contextlib.suppress(Exception):
                writer.stop()
        for path in self.paths:
            if path.suffix.lower() == ".log":
                with contextlib.suppress(OSError):
                    truncate_to_last_line(path)

    def __enter__(self) -> FrameRecorder:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def truncate_to_last_line(path: Path, chunk_bytes: int = 4096) -> int:
    """Cut the text file ``path`` just after its last newline; returns the new size in bytes.

    Needs no free space (``os.truncate``), so it works on the full disk that cut the line.
    """
    size = path.stat().st_size
    with path.open("rb") as handle:
        end = size
        while end > 0:
            start = max(0, end - chunk_bytes)
            handle.seek(start)
            index = handle.read(end - start).rfind(b"\n")
            if index >= 0:
                keep = start + index + 1
                break
            end = start
        else:
            keep = 0
    if keep != size:
        os.truncate(path, keep)
    return keep


class RecordingBus:
    """A bus whose sent and received frames all go to a :class:`FrameRecorder`."""

    def __init__(self, bus: can.BusABC, recorder: FrameRecorder) -> None:
        self.bus = bus
        self.recorder = recorder

    def send(self, message: can.Message, t_s: float | None = None,
             timeout: float | None = None) -> None:
        """Send ``message`` and record it as transmitted."""
        self.bus.send(message, timeout=timeout)
        message.is_rx = False
        self.recorder.record(message, t_s)

    def recv(self, timeout: float | None = None, t_s: float | None = None) -> can.Message | None:
        """Receive one frame (``None`` after ``timeout`` s) and record it as received."""
        message = self.bus.recv(timeout)
        if message is not None:
            message.is_rx = True
            self.recorder.record(message, t_s)
        return message


class Sniffer:
    """Records everything a bus receives, in a python-can ``Notifier`` thread."""

    def __init__(self, bus: can.BusABC, recorder: FrameRecorder) -> None:
        self._recorder = recorder
        self._notifier = can.Notifier(bus, [_RecorderListener(recorder)], timeout=0.1)

    def stop(self) -> None:
        """Stop the notifier (before the bus is shut down) and close the files."""
        self._notifier.stop()
        self._recorder.close()


class _RecorderListener(can.Listener):
    def __init__(self, recorder: FrameRecorder) -> None:
        self._recorder = recorder

    def on_message_received(self, msg: can.Message) -> None:
        self._recorder.record(msg)
