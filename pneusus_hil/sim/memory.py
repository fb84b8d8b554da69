"""How much memory an offline run needs, refused before its first step when it does not fit.

An offline run keeps every control period as one row of float64 columns: the plant stepper
preallocates its :data:`~plant_emulator.stepper.PLANT_COLUMNS` (12) for
``round(duration_s / period_s) + 1`` rows, and the closed loop one column per signal the
controller reports (1 for passive, 13 for the proposed controller). So the largest in-range
run, 3600 s at 20 kHz, has 72,000,001 rows of about 0.58 GB per column.

Estimate (bytes = rows x 8 x columns), with the columns of each run:

* kept after the run (its :class:`~pneusus_hil.sim.closed_loop.RunResult`): the copied plant
  columns, the controller's signal columns and :data:`RESULT_EXTRA_COLUMNS` (the true tracking
  error, slack);
* while a run is running, once: :data:`WORKING_COLUMNS` (the stepper's preallocated plant
  columns until they are copied, and the KPI computation's temporaries);
* drawing the figures (``compare``): :data:`FIGURE_COLUMNS` and :data:`FIGURE_COLUMNS_PER_RUN`
  per run.

The constants were measured with ``tracemalloc`` on the paper scenario (``simulate`` of every
controller, ``compare`` of the paper's five); ``tests/sim/test_memory.py`` checks that the
estimate stays above the measured peak.

Rule: a run (or the set of runs of ``compare`` and of the suite's parallel workers) is refused
when its estimate exceeds :data:`USABLE_FRACTION` of the memory available now: the smaller of
``MemAvailable`` in ``/proc/meminfo`` and the room left under the cgroup's memory limit
(``memory.max - memory.current``, cgroup v2). Where neither can be read (not Linux), the
available memory is taken as :data:`FALLBACK_AVAILABLE_BYTES`. The refusal is one line
(:class:`RunTooLargeError`, exit code 2) that says how much the run needs and how much may be
used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from plant_emulator.stepper import PLANT_COLUMNS
from pneusus_hil.control.base import Controller
from pneusus_hil.errors import PneususError

BYTES_PER_VALUE = 8
"""float64."""
RESULT_EXTRA_COLUMNS = 2
"""Columns a result keeps besides the plant's and the controller's: the true tracking error and
one of slack."""
WORKING_COLUMNS = 24
"""Columns in use only while a run runs: the stepper's 12 preallocated plant columns and 12 of
KPI temporaries (measured: 12)."""
FIGURE_COLUMNS = 96
"""Columns in use while the figures are drawn, whatever the number of runs (the funnel edges
and the reference trajectory on the common time axis, the zoomed panels' copies; measured with
the print figures: about 92)."""
FIGURE_COLUMNS_PER_RUN = 36
"""Further columns per run while the figures are drawn (measured: about 34; each run is drawn
in its overview and again in a zoom or per-controller panel)."""
USABLE_FRACTION = 0.8
"""Share of the available memory an offline run may take; the rest is left to the machine."""
FALLBACK_AVAILABLE_BYTES = 4 * 1024**3
"""Available memory assumed where it cannot be read (4 GiB)."""

MEMINFO = Path("/proc/meminfo")
CGROUP = Path("/sys/fs/cgroup")
SELF_CGROUP = Path("/proc/self/cgroup")


class RunTooLargeError(PneususError):
    """An offline run would need more memory than may be used; the message says both."""


@dataclass(frozen=True)
class MemoryEstimate:
    """The memory an offline run (or a set of runs) needs.

    Attributes:
        rows: rows of the longest run (control periods + 1).
        columns: float64 columns in all (kept, working and figure columns).
        runs: runs kept in memory together.
    """

    rows: int
    columns: int
    runs: int = 1

    @property
    def bytes(self) -> int:
        """Estimated peak in bytes."""
        return self.rows * self.columns * BYTES_PER_VALUE


def run_rows(duration_s: float, rate_hz: float) -> int:
    """Rows of a run of ``duration_s`` (s) at ``rate_hz`` (Hz), as the plant stepper counts
    them."""
    return round(duration_s / (1.0 / rate_hz)) + 1


def count_signal_columns(controller: Controller) -> int:
    """How many signal columns ``controller`` records: its ``signal_names`` (every step reports
    exactly those, ``tests/control/test_protocol.py``). The controller is not stepped."""
    return len(controller.signal_names)


def estimate_memory(rows: int, signal_counts: Sequence[int], figures: bool = False
                    ) -> MemoryEstimate:
    """The estimate for runs of ``rows`` rows whose controllers record ``signal_counts``
    signal columns each, kept together (``compare``); ``figures``: they are drawn too."""
    kept = sum(len(PLANT_COLUMNS) + signals + RESULT_EXTRA_COLUMNS for signals in signal_counts)
    drawn = FIGURE_COLUMNS + FIGURE_COLUMNS_PER_RUN * len(signal_counts) if figures else 0
    return MemoryEstimate(rows, kept + WORKING_COLUMNS + drawn, len(signal_counts))


def available_memory() -> tuple[int, str]:
    """The memory available now in bytes, and where the number comes from."""
    candidates: list[tuple[int, str]] = []
    meminfo = _meminfo_available()
    if meminfo is not None:
        candidates.append((meminfo, "MemAvailable in /proc/meminfo"))
    cgroup = _cgroup_room()
    if cgroup is not None:
        candidates.append((cgroup, f"the memory limit of the cgroup ({CGROUP})"))
    if not candidates:
        return FALLBACK_AVAILABLE_BYTES, "a fixed assumption (no /proc/meminfo)"
    return min(candidates)


def check_memory(estimate: MemoryEstimate, what: str) -> None:
    """Raise :class:`RunTooLargeError` when ``estimate`` exceeds :data:`USABLE_FRACTION` of
    :func:`available_memory`; ``what`` describes the run(s) in the message."""
    available, origin = available_memory()
    usable = int(USABLE_FRACTION * available)
    if estimate.bytes <= usable:
        return
    runs = f" x {estimate.runs} runs kept together" if estimate.runs > 1 else ""
    raise RunTooLargeError(
        f"{what} needs about {format_bytes(estimate.bytes)} of memory ({estimate.rows:,} rows"
        f"{runs}, {estimate.columns} float64 columns in all), more than the "
        f"{format_bytes(usable)} it may use ({100 * USABLE_FRACTION:.0f} % of "
        f"{format_bytes(available)} available: {origin}); shorten the duration or lower the "
        "rate")


def format_bytes(value: float) -> str:
    """``14.1 GB`` (decimal units)."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if value >= size:
            return f"{value / size:.1f} {unit}"
    return f"{value:.0f} B"


def _meminfo_available() -> int | None:
    try:
        for line in MEMINFO.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_room() -> int | None:
    """``memory.max - memory.current`` of this process's cgroup v2 (``None``: no limit)."""
    try:
        relative = ""
        for line in SELF_CGROUP.read_text().splitlines():
            if line.startswith("0::"):
                relative = line[3:].lstrip("/")
        directory = CGROUP / relative
        limit = (directory / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((directory / "memory.current").read_text().strip()))
    except (OSError, ValueError):
        return None
