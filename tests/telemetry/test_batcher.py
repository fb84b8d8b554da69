"""Per-step batching: blocks by size and age, drops counted when the receiver refuses."""

from __future__ import annotations

import numpy as np

from pneusus_hil.telemetry.batcher import BlockBatcher


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def test_a_full_block_is_sent_and_a_fresh_one_started() -> None:
    sent: list[np.ndarray] = []
    batcher = BlockBatcher(3, lambda block: sent.append(block) or True, block_rows=4,
                           flush_interval_s=10.0, clock=FakeClock())
    for row in range(9):
        batcher.append((row, 2.0 * row, -row))
    assert [len(block) for block in sent] == [4, 4]
    np.testing.assert_array_equal(sent[1][:, 0], [4, 5, 6, 7])
    sent[0][0, 0] = 99.0  # the receiver owns its block: later rows never overwrite it
    batcher.append((9, 18.0, -9))
    batcher.flush()
    assert sent[0][0, 0] == 99.0
    np.testing.assert_array_equal(sent[2], [[8, 16, -8], [9, 18, -9]])
    assert batcher.rows_sent == 10 and batcher.rows_dropped == 0


def test_a_block_leaves_when_its_first_row_is_older_than_the_interval() -> None:
    clock = FakeClock()
    sent: list[np.ndarray] = []
    batcher = BlockBatcher(1, lambda block: sent.append(block) or True, block_rows=1000,
                           flush_interval_s=0.04, clock=clock)
    for step in range(100):  # 1 kHz for 100 ms
        clock.now_s = step * 0.001
        batcher.append((step,))
    assert [len(block) for block in sent] == [41, 41]
    assert batcher.rows_appended == 100


def test_refused_blocks_are_dropped_and_counted() -> None:
    batcher = BlockBatcher(2, lambda block: False, block_rows=5, clock=FakeClock())
    for row in range(12):
        batcher.append((row, row))
    batcher.flush()
    assert batcher.rows_dropped == 12 and batcher.blocks_dropped == 3
    assert batcher.rows_sent == 0
