"""Bounded loop-timing statistics: a fixed log-spaced histogram instead of a list per period.

A service that runs for days at 500 Hz must not keep one float per period (43 million a day).
:class:`DurationHistogram` keeps counts in logarithmic bins (``bins_per_decade`` per decade from
``lowest_s`` to ``highest_s``, plus one bin below and one above), the exact count, sum and
maximum; its quantiles are exact to within one bin (about 6 % relative at 40 bins per decade).
Memory is constant: a few hundred integers whatever the run length.
"""

from __future__ import annotations

import math

import numpy as np


class DurationHistogram:
    """Durations in s, counted in fixed logarithmic bins.

    Args:
        lowest_s: lower edge of the first regular bin (durations below fall in an underflow bin).
        highest_s: upper edge of the last regular bin (durations above: an overflow bin).
        bins_per_decade: resolution; the relative width of a bin is 10^(1/bins_per_decade) - 1.
    """

    def __init__(self, lowest_s: float = 1e-6, highest_s: float = 10.0,
                 bins_per_decade: int = 40) -> None:
        if not (0.0 < lowest_s < highest_s and bins_per_decade >= 1):
            raise ValueError("the histogram needs 0 < lowest_s < highest_s and >= 1 bin a decade")
        self.lowest_s = lowest_s
        self.bins_per_decade = bins_per_decade
        decades = math.log10(highest_s / lowest_s)
        self._regular = math.ceil(decades * bins_per_decade)
        self._counts = np.zeros(self._regular + 2, dtype=np.int64)
        self._log_lowest = math.log10(lowest_s)
        self.count = 0
        self.total_s = 0.0
        self.maximum_s = 0.0

    def add(self, duration_s: float) -> None:
        """Count one duration in s (non-finite or negative values count as 0 s)."""
        if not (duration_s > 0.0 and math.isfinite(duration_s)):
            duration_s = 0.0
        if duration_s < self.lowest_s:
            index = 0
        else:
            position = (math.log10(duration_s) - self._log_lowest) * self.bins_per_decade
            index = min(int(position) + 1, self._regular + 1)
        self._counts[index] += 1
        self.count += 1
        self.total_s += duration_s
        if duration_s > self.maximum_s:
            self.maximum_s = duration_s

    def _upper_edge_s(self, index: int) -> float:
        if index == 0:
            return self.lowest_s
        if index > self._regular:
            return self.maximum_s
        return self.lowest_s * 10.0 ** (index / self.bins_per_decade)

    def quantile_s(self, fraction: float) -> float:
        """The duration below which ``fraction`` (0..1) of the counts lie, in s: the upper edge
        of the bin that holds it (never above the maximum); NaN when empty."""
        if self.count == 0:
            return math.nan
        rank = max(1, math.ceil(fraction * self.count))
        index = int(np.searchsorted(np.cumsum(self._counts), rank))
        return min(self._upper_edge_s(index), self.maximum_s)
