"""Stuck sensor readings: a channel that stops changing while the corner visibly moves.

A sensor (or the node that sends its frames) can fail by repeating one value with a live E2E
counter and a valid CRC: nothing on the bus shows it, and the controllers then act on a corner
that is not there. On the fault bench (ISO 8608 class C at 20 m/s, 500 Hz, a reading stuck from
3 s to the end of a 10 s run) a stuck body height took every active controller of the physical
corner to the bump stops (max|RSD| 1.30, proposed_road Wk 1.16 against passive's 0.69 m/s^2),
and a stuck pressure took the paper plant's body 18 cm away with four funnel losses.

The rule, per channel (body height, wheel height, bellow pressure, as decoded): the reading
has kept exactly one value for ``time_s`` while a height that moves it moved over that time by
at least ``height_motion_m``: for the body height the wheel height, for the wheel height the
body height, for the pressure either height. It rests on the physics of the corner, not on any
road: a change of deflection changes the suspension's force, which moves both masses (3 mm
against the suspension's 16 kN/m is 50 N, a quarter of a millimetre of the tire, 25 wire
steps of 10 um), and the bellow's volume, which moves its pressure by kilopascals. A pressure is
no proof that the heights move: the paper plant's pressure moves 4 kPa in its first 0.12 s
while the body reads 0 (that rule took a smooth road's start for a stuck body height), so
only the heights count as motion. A corner at rest keeps every reading still, and nothing is
flagged. A reading at the edge of its DBC range is not judged here (the range rules handle a
saturated sensor).

The rule needs sensors whose readings carry noise, as real ones do: a noisy reading does not
repeat one value 25 times. A noise-free reading can keep still legitimately, and on the paper
plant (noise-free, 500 Hz, 0.05 s, 3 mm) the rule flagged 27 of 384 fault-free lock-step runs
of the built-in and random suites: passive's pressure (the paper model's deviation pressure
barely moves with the deflection near 0), LQR's and sky-hook's wheel on bumps (an active
force can move the body without changing the force on the wheel), and once proposed_road's
body on class B at 10 m/s (it held the body within 10 um for 50 ms). So it is off by default
(``time_s = 0``); README, "Faults", says what it does with noisy sensors.

A stuck channel makes the period's inputs invalid: the daemon goes SAFE (0 V, the corner rides
passive) and comes back through the ordinary recovery once the reading moves again. The class
is pure: values in, flags out, time counted in periods.
"""

from __future__ import annotations

from dataclasses import dataclass

from pneusus_hil.config import replace_numbers

CHANNELS: tuple[str, ...] = ("body_height_m", "wheel_height_m", "bellow_pressure_pa")
"""The judged readings, in the order of :meth:`StuckReadingDetector.update`'s arguments."""


@dataclass(frozen=True)
class StuckReadingSettings:
    """When a reading counts as stuck (SI units).

    Attributes:
        time_s: how long a reading must keep one value (s); 0 switches the check off.
        height_motion_m: how far a height must have moved meanwhile to prove motion (m).
    """

    time_s: float = 0.0
    height_motion_m: float = 0.003

    @classmethod
    def from_table(cls, values: dict, prefix: str = "stuck_readings.",
                   source: str | None = None) -> StuckReadingSettings:
        """From a TOML table; unknown fields and out-of-range values are ConfigErrors."""
        bounds: dict[str, tuple[float | None, float | None]] = {
            "time_s": (0.0, 60.0),
            "height_motion_m": (1e-5, 1.0),
        }
        return replace_numbers(cls(), values, prefix, source, bounds)


class StuckReadingDetector:
    """Flags the readings that are stuck (module docstring); one :meth:`update` a period."""

    def __init__(self, settings: StuckReadingSettings, period_s: float,
                 limits: tuple[float, ...] | None = None) -> None:
        """``limits``: (low, high) of each channel's DBC range, in :data:`CHANNELS` order (a
        reading on one of them is never flagged); ``None``: no limits."""
        self.settings = settings
        inf = float("inf")
        self._limits = tuple(limits) if limits is not None else (-inf, inf) * 3
        if len(self._limits) != 6:
            raise ValueError("limits: (low, high) of each of the three channels")
        self._enabled = settings.time_s > 0.0
        self._periods = max(1, round(settings.time_s / period_s))
        """Periods a reading must keep one value."""
        self._motion = settings.height_motion_m
        self.stuck_periods = 0
        """Periods with at least one reading flagged."""
        self.reset()

    def reset(self) -> None:
        """Forget the history (the next reading of each channel starts its count)."""
        self._last: list[float | None] = [None, None, None]
        self._still = [0, 0, 0]
        """Consecutive periods each reading has kept its value."""
        self._low = [[0.0, 0.0, 0.0] for _ in CHANNELS]
        self._high = [[0.0, 0.0, 0.0] for _ in CHANNELS]
        """Per judged channel, the heights' range since it last changed."""

    def update(self, body_height_m: float, wheel_height_m: float,
               bellow_pressure_pa: float) -> tuple[bool, bool, bool]:
        """Take one period's readings (m, m, Pa); return which of them are stuck."""
        if not self._enabled:
            return False, False, False
        values = (body_height_m, wheel_height_m, bellow_pressure_pa)
        last, still, low, high = self._last, self._still, self._low, self._high
        flags = [False, False, False]
        for channel in range(3):
            value = values[channel]
            low_of, high_of = low[channel], high[channel]
            if value != last[channel]:
                last[channel] = value
                still[channel] = 0
                low_of[:] = values
                high_of[:] = values
                continue
            still[channel] += 1
            moved = False
            for other in (0, 1):  # the heights: the pressure is no proof (module doc)
                if other == channel:
                    continue
                reading = values[other]
                if reading < low_of[other]:
                    low_of[other] = reading
                elif reading > high_of[other]:
                    high_of[other] = reading
                if high_of[other] - low_of[other] >= self._motion:
                    moved = True
            flags[channel] = (moved and still[channel] >= self._periods
                              and self._limits[2 * channel] < value
                              < self._limits[2 * channel + 1])
        if flags[0] or flags[1] or flags[2]:
            self.stuck_periods += 1
        return flags[0], flags[1], flags[2]
