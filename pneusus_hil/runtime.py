"""Process set-up for the real-time loops (daemon, emulator): what to do once, before the loop."""

from __future__ import annotations

import gc


def freeze_start_objects() -> None:
    """Collect once, then move every object made so far (numpy, scipy, cantools, the
    controllers' tables: about 130,000 in the daemon) into the collector's permanent generation.

    A full collection of them took about 100 ms on this 2-core VM: 50 periods at 500 Hz, so the
    sensor monitor's 3-period timeout would send the daemon SAFE whenever one ran. After the
    freeze the loop's own few surviving objects are all a collection has to scan (measured:
    0.00 ms for every generation). Call it once start-up is done, right before the loop.
    """
    gc.collect()
    gc.freeze()
