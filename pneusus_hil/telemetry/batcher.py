"""Per-step batching into preallocated numpy blocks (the only telemetry work in the loop).

:meth:`BlockBatcher.append` copies one row into the current block; when the block is full or
its first row is older than ``flush_interval_s`` (wall clock), the block is handed to ``send``
and a fresh block is allocated. ``send`` returns False when it could not take the block (the
bounded pipe is full, the logger is gone): the block's rows are dropped and counted, never
waited for.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

DEFAULT_BLOCK_ROWS = 256
"""Rows per block at most. The channel caps it to one atomic pipe write (18 daemon rows, 34
emulator rows), so a daemon block leaves every 18-36 ms at 1000-500 Hz."""
DEFAULT_FLUSH_INTERVAL_S = 0.04
"""A block leaves at most this long (wall clock) after its first row (20-50 ms is the aim)."""

Clock = Callable[[], float]
Send = Callable[[np.ndarray], bool]


class BlockBatcher:
    """Rows of ``column_count`` floats collected into blocks of at most ``block_rows`` rows."""

    def __init__(self, column_count: int, send: Send, block_rows: int = DEFAULT_BLOCK_ROWS,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 clock: Clock = time.perf_counter) -> None:
        if block_rows < 1 or column_count < 1:
            raise ValueError("a block needs at least one row and one column")
        self.column_count = column_count
        self.block_rows = block_rows
        self.flush_interval_s = flush_interval_s
        self._send = send
        self._clock = clock
        self._block = np.empty((block_rows, column_count))
        self._count = 0
        self._first_row_s = 0.0
        self.rows_appended = 0
        self.rows_sent = 0
        self.rows_dropped = 0
        self.blocks_sent = 0
        self.blocks_dropped = 0

    def append(self, row: Sequence[float]) -> None:
        """Copy one row (``column_count`` floats) in; send the block when it is due."""
        count = self._count
        self._block[count] = row
        self._count = count + 1
        self.rows_appended += 1
        now_s = self._clock()
        if count == 0:
            self._first_row_s = now_s
        if self._count == self.block_rows or now_s - self._first_row_s >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Hand over the rows collected so far (if any) and start a fresh block."""
        count = self._count
        if count == 0:
            return
        block = self._block[:count]
        self._block = np.empty((self.block_rows, self.column_count))
        self._count = 0
        if self._send(block):
            self.rows_sent += count
            self.blocks_sent += 1
        else:
            self.rows_dropped += count
            self.blocks_dropped += 1
