"""Blocks of float64 rows from the loop to the logger through a non-blocking pipe.

The loop's side has no thread: each block is one ``os.write`` of at most ``PIPE_BUF`` bytes
(4096 on Linux) on a pipe opened ``O_NONBLOCK``. POSIX makes such a write atomic: the whole
block goes in, or the write fails with ``EAGAIN`` because the pipe is full, and the block is
dropped and counted. ``multiprocessing.Queue`` was measured here to hold the loop up: its
feeder thread pickles and writes while holding the GIL, and when that ordinary-priority thread
is preempted a real-time loop waits for the GIL (up to tens of ms). The framing is that of
``multiprocessing.connection.Connection`` (4-byte big-endian length, then the payload), so
the logger reads with ``recv_bytes``; the payload is the block's raw float64 bytes, row-major.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import struct

import numpy as np

MESSAGE_BYTES = getattr(select, "PIPE_BUF", 4096)
"""Largest write the kernel keeps whole (POSIX requires at least 512; Linux has 4096)."""
_HEADER = struct.Struct("!i")
_FLOAT_BYTES = 8
_SET_PIPE_SIZE = getattr(fcntl, "F_SETPIPE_SZ", 1031)
_GET_PIPE_SIZE = getattr(fcntl, "F_GETPIPE_SZ", 1032)


def rows_per_message(column_count: int) -> int:
    """Rows of ``column_count`` float64 that fit one atomic write."""
    rows = (MESSAGE_BYTES - _HEADER.size) // (_FLOAT_BYTES * column_count)
    if rows < 1:
        raise ValueError(f"a row of {column_count} floats does not fit {MESSAGE_BYTES} bytes")
    return rows


def grow_pipe(fd: int, capacity_bytes: int) -> int:
    """Ask for a pipe buffer of ``capacity_bytes`` (Linux); return what the pipe has."""
    # Above /proc/sys/fs/pipe-max-size, or not Linux: the default (64 KiB) stays.
    with contextlib.suppress(OSError):
        fcntl.fcntl(fd, _SET_PIPE_SIZE, capacity_bytes)
    try:
        return int(fcntl.fcntl(fd, _GET_PIPE_SIZE))
    except OSError:
        return 0


class BlockWriter:
    """The loop's end of the pipe: one non-blocking, atomic write per block."""

    def __init__(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self.fd = fd
        self.broken = False
        """The reader is gone (every later block is refused without a system call)."""

    def send(self, block: np.ndarray) -> bool:
        """Write ``block`` (rows x columns float64) whole; False if full or the reader is gone."""
        if self.broken:
            return False
        payload = np.ascontiguousarray(block, dtype=np.float64).tobytes()
        message = _HEADER.pack(len(payload)) + payload
        if len(message) > MESSAGE_BYTES:
            raise ValueError(f"a block of {len(message)} bytes would not be written atomically")
        try:
            os.write(self.fd, message)
        except BlockingIOError:
            return False
        except OSError:  # EPIPE: the logger process ended
            self.broken = True
            return False
        return True


def block_of(payload: bytes, column_count: int) -> np.ndarray:
    """The rows x columns block of a message payload (read-only view)."""
    return np.frombuffer(payload, dtype=np.float64).reshape(-1, column_count)
