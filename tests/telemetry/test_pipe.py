"""The loop-to-logger pipe: whole blocks or none, never a wait, a gone reader noticed."""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest

from pneusus_hil.telemetry.layout import DAEMON_COLUMNS
from pneusus_hil.telemetry.pipe import (
    MESSAGE_BYTES,
    BlockWriter,
    block_of,
    grow_pipe,
    rows_per_message,
)

COLUMNS = len(DAEMON_COLUMNS)


def test_blocks_arrive_whole_and_in_order() -> None:
    reader, writer_end = multiprocessing.get_context("spawn").Pipe(duplex=False)
    writer = BlockWriter(writer_end.fileno())
    rows = rows_per_message(COLUMNS)
    blocks = [np.arange(rows * COLUMNS, dtype=float).reshape(rows, COLUMNS) + k for k in range(5)]
    assert all(writer.send(block) for block in blocks)
    for block in blocks:
        np.testing.assert_array_equal(block_of(reader.recv_bytes(), COLUMNS), block)
    with pytest.raises(ValueError, match="atomically"):
        writer.send(np.zeros((rows + 1, COLUMNS)))
    writer_end.close()
    with pytest.raises(EOFError):
        reader.recv_bytes()


def test_a_full_pipe_refuses_at_once_and_a_gone_reader_is_noticed() -> None:
    reader, writer_end = multiprocessing.get_context("spawn").Pipe(duplex=False)
    capacity = grow_pipe(writer_end.fileno(), 4 * MESSAGE_BYTES)
    writer = BlockWriter(writer_end.fileno())
    block = np.zeros((rows_per_message(COLUMNS), COLUMNS))
    assert not os.get_blocking(writer_end.fileno()), "the loop's end never waits"
    accepted = sum(writer.send(block) for _ in range(1000))
    assert 0 < accepted < 1000
    assert accepted * MESSAGE_BYTES // 2 <= capacity
    reader.close()
    assert not writer.send(block) and writer.broken
    writer_end.close()


def test_rows_per_message_fit_one_atomic_write() -> None:
    for columns in (1, 15, COLUMNS, 500):
        rows = rows_per_message(columns)
        assert 4 + 8 * rows * columns <= MESSAGE_BYTES < 4 + 8 * (rows + 1) * columns
    with pytest.raises(ValueError):
        rows_per_message(MESSAGE_BYTES)
