"""The loop's side of telemetry: a batcher feeding a separate logger process.

:class:`TelemetryChannel` starts the logger (:mod:`pneusus_hil.telemetry.logger`) with the
multiprocessing context ``"spawn"`` (``fork`` with Rerun is known to hang) and hands it blocks
through a bounded buffer without waiting: a pipe written non-blocking, one atomic write per
block (:mod:`pneusus_hil.telemetry.pipe`; no thread in this process, so no GIL to wait for).
A full pipe or a dead logger drops the block and counts it. This process never imports Rerun
and never waits for the logger while running; only :meth:`TelemetryChannel.wait_ready` (at
start-up) and :meth:`TelemetryChannel.close` wait, bounded, then the logger is stopped.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pneusus_hil.telemetry.batcher import (
    DEFAULT_BLOCK_ROWS,
    DEFAULT_FLUSH_INTERVAL_S,
    BlockBatcher,
)
from pneusus_hil.telemetry.layout import LAYOUTS
from pneusus_hil.telemetry.pipe import MESSAGE_BYTES, BlockWriter, grow_pipe, rows_per_message
from pneusus_hil.telemetry.sink import SinkSettings
from pneusus_hil.telemetry.stream import StreamSettings

DEFAULT_QUEUE_BLOCKS = 256
"""Blocks the pipe holds (1 MiB, the usual pipe-max-size; 4.6 s of daemon rows at 1 kHz)
before blocks are dropped."""
CLOSE_TIMEOUT_S = 15.0
READY_TIMEOUT_S = 15.0
"""Longest start-up wait for the logger (a spawned viewer may take 10 s to listen)."""
LOGGER_NICENESS = 10
"""Nice level of the logger where ``SCHED_IDLE`` is not available."""


@dataclass(frozen=True)
class TelemetryReport:
    """What became of the rows of one run (counts of rows, one row per period)."""

    sink: str
    rows_recorded: int
    rows_written: int
    rows_dropped_in_loop: int
    problem: str = ""

    @property
    def rows_lost(self) -> int:
        """Rows that never reached the sink, for whatever reason."""
        return max(self.rows_recorded - self.rows_written, 0)

    def line(self) -> str:
        """One line for the run's output."""
        if self.rows_lost == 0:
            return f"telemetry: {self.rows_written} rows to {self.sink}, none lost"
        reasons = []
        if self.problem:
            reasons.append(self.problem)
        if self.rows_dropped_in_loop:
            reasons.append(f"{self.rows_dropped_in_loop} dropped at the full pipe")
        why = "; ".join(reasons) or "the logger did not finish"
        return (f"telemetry: {self.rows_lost} of {self.rows_recorded} rows lost ({self.sink}: "
                f"{why}); the control loop was not held up")


class TelemetryChannel:
    """Batches rows of ``stream.source``'s layout and ships them to a logger process.

    Args:
        sink: where the logger sends the rows.
        stream: what it logs, into which recording.
        block_rows: most rows per block (capped to one atomic pipe write).
        flush_interval_s: a block leaves at most this long after its first row (s).
        queue_blocks: blocks the pipe holds before new blocks are dropped.
    """

    def __init__(self, sink: SinkSettings, stream: StreamSettings,
                 block_rows: int = DEFAULT_BLOCK_ROWS,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 queue_blocks: int = DEFAULT_QUEUE_BLOCKS) -> None:
        self.sink = sink
        self.stream = stream
        context = multiprocessing.get_context("spawn")
        column_count = len(LAYOUTS[stream.source].columns)
        reader, self._pipe = context.Pipe(duplex=False)
        self.pipe_capacity_bytes = grow_pipe(self._pipe.fileno(), queue_blocks * MESSAGE_BYTES)
        self._writer = BlockWriter(self._pipe.fileno())
        # Only the logger puts (start-up "ready", final counts): no feeder thread in this process.
        self._results: Any = context.Queue()
        self._process = context.Process(
            target=_logger_main, args=(sink, stream, reader, self._results),
            name=f"pneusus-telemetry-{stream.source}", daemon=True,
        )
        self._process.start()
        reader.close()  # the logger's copy is the only reader: its end means EPIPE here
        self._ready = False
        self._final: dict[str, Any] | None = None
        self._batcher = BlockBatcher(column_count, self._writer.send,
                                     min(block_rows, rows_per_message(column_count)),
                                     flush_interval_s)
        self._closed: TelemetryReport | None = None

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        """Wait until the logger has imported Rerun and opened its sink (start-up only).

        Called before the loop starts, so the logger's heavy start does not compete with the
        first control periods for the CPU. Returns False after ``timeout_s`` or if the logger
        ended; the channel works either way (rows wait in the pipe or are dropped).
        """
        deadline = time.monotonic() + timeout_s
        while not self._ready and self._final is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            try:
                message = self._results.get(timeout=min(remaining, 0.1))
            except queue.Empty:
                if not self._process.is_alive():
                    return False
                continue
            if message.get("ready"):
                self._ready = True
            else:
                self._final = message
        return self._ready

    def append(self, row: Sequence[float]) -> None:
        """Copy one row into the current block (the loop's only telemetry call per period)."""
        self._batcher.append(row)

    @property
    def rows_recorded(self) -> int:
        """Rows appended so far."""
        return self._batcher.rows_appended

    def close(self, close_timeout_s: float = CLOSE_TIMEOUT_S) -> TelemetryReport:
        """Send what is left, let the logger finish its sink, and report (idempotent)."""
        if self._closed is not None:
            return self._closed
        self._batcher.flush()
        self._pipe.close()  # end of data: the logger writes what it has and reports
        result: dict[str, Any] = {}
        if self._process.is_alive():
            result = self._final_report(close_timeout_s) or {
                "problem": f"the logger did not finish within {close_timeout_s:g} s"}
        else:
            result = self._final_report(0.1) or {}
        self._process.join(timeout=1.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=1.0)
        self._results.close()
        problem = result.get("problem", "")
        if not result and not problem:
            problem = f"the logger process ended early (exit code {self._process.exitcode})"
        self._closed = TelemetryReport(
            sink=self.sink.describe(),
            rows_recorded=self._batcher.rows_appended,
            rows_written=int(result.get("rows_written", 0)),
            rows_dropped_in_loop=self._batcher.rows_dropped,
            problem=problem,
        )
        return self._closed


    def _final_report(self, timeout_s: float) -> dict[str, Any] | None:
        """The logger's last message (its counts), skipping the start-up "ready"."""
        if self._final is not None:
            return self._final
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0.0:
            try:
                message = self._results.get(timeout=remaining)
            except queue.Empty:
                return None
            if not message.get("ready"):
                self._final = message
                return message
        return None


def lower_priority() -> str:
    """Run this process only on otherwise idle CPU (Linux ``SCHED_IDLE``), else nice it.

    Returns what was done ("SCHED_IDLE", "nice 10" or "unchanged").
    """
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return "SCHED_IDLE"
        except OSError:
            pass
    try:
        os.nice(LOGGER_NICENESS)
    except OSError:
        return "unchanged"
    return f"nice {LOGGER_NICENESS}"


def _logger_main(sink: SinkSettings, stream: StreamSettings, blocks: Any, results: Any) -> None:
    """Entry point of the logger process (imports Rerun there, not here).

    Its priority is lowered first, before the heavy Rerun import (Rerun's threads inherit it):
    when the loop and the logger want the same CPU, the loop wins.
    """
    lower_priority()
    from pneusus_hil.telemetry.logger import run_logger

    run_logger(sink, stream, blocks, results)
