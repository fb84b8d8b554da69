"""The sensor frames' rate against the daemon's ``rate_hz`` (real time only).

Every sensor frame is one control period of ``1 / rate_hz``: the estimator and the controllers
integrate with that period whatever the corner sends. A corner that sends at another rate
therefore runs every filter at the wrong speed, and nothing else notices: on the fault bench
(ISO 8608 class C at 20 m/s) 250 Hz frames into a 500 Hz daemon rode worse than passive
(proposed_road 0.655 against 0.613 m/s^2 Wk, 0.497 at the right rate) with no fault raised.

:class:`FrameRateCheck` averages the intervals between sensor frames over windows of
``window_frames`` frames (intervals longer than ``MAXIMUM_COUNTED_PERIODS`` periods are losses
or outages, which the receive monitor handles, and are left out) and reports, once, a window
whose mean interval is more than ``tolerance`` away from the period. It is a diagnostic: the
daemon keeps running (a wrong rate is a configuration to correct, not a fault to ride out).
Lock-step runs have no wall-clock frame times, so the service uses it in real time only. Pure:
times in, text out.
"""

from __future__ import annotations

MAXIMUM_COUNTED_PERIODS = 4.0
"""Intervals longer than this many periods are not counted (lost frames, outages)."""


class FrameRateCheck:
    """Warns once when the sensor frames' mean interval is not the configured period."""

    def __init__(self, period_s: float, window_frames: int = 500,
                 tolerance: float = 0.25) -> None:
        if not period_s > 0.0 or window_frames < 1 or not 0.0 < tolerance < 1.0:
            raise ValueError("period_s > 0, window_frames >= 1 and 0 < tolerance < 1 needed")
        self.period_s = period_s
        self.window_frames = window_frames
        self.tolerance = tolerance
        self.mean_interval_s: float | None = None
        """The latest complete window's mean interval (s); ``None`` before the first."""
        self.warned = False
        self._previous_s: float | None = None
        self._sum_s = 0.0
        self._count = 0

    def update(self, t_s: float) -> str | None:
        """Take the arrival time of a sensor frame (s, monotonic); return the warning the
        first time a window's mean interval is off the period, else ``None``."""
        previous_s, self._previous_s = self._previous_s, t_s
        if previous_s is None:
            return None
        interval_s = t_s - previous_s
        if not 0.0 < interval_s <= MAXIMUM_COUNTED_PERIODS * self.period_s:
            return None
        self._sum_s += interval_s
        self._count += 1
        if self._count < self.window_frames:
            return None
        mean_s = self.mean_interval_s = self._sum_s / self._count
        self._sum_s, self._count = 0.0, 0
        if self.warned or abs(mean_s / self.period_s - 1.0) <= self.tolerance:
            return None
        self.warned = True
        return (f"sensor frames arrive every {1e3 * mean_s:.2f} ms on average ("
                f"{1.0 / mean_s:.0f} Hz), but [daemon] rate_hz = {1.0 / self.period_s:g} "
                f"expects {1e3 * self.period_s:.2f} ms: the estimator and the controllers "
                "step with the configured period; set rate_hz to the corner's rate")
