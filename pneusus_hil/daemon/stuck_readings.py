"""Stuck sensor readings: a channel that stops changing while the corner visibly moves.

A sensor (or the node that sends its frames) can fail by repeating one value with a live E2E
counter and a valid CRC: nothing on the bus shows it, and the controllers then act on a corner
that is not there. On the fault bench (ISO 8608 class C at 20 m/s, 500 Hz, a reading stuck from
3 s to the end of a 10 s run) a stuck body height took every active controller of the physical
corner to the bump stops (max|RSD| 1.30, proposed_road Wk 1.16 against passive's 0.69 m/s^2),
and a stuck pressure took the paper plant's body 18 cm away (proposed_road, four funnel
losses) and 41 cm away (LQR, sky-hook).

The rules, per reading as decoded, each with its own time (0: the reading is not judged):

* **bellow pressure** (``bellow_pressure_time_s``, default 0.05 s): one value for that long
  with the valve held at ``valve_motion_v`` (1 V) or more in every one of those periods: 1 V
  moves about 1.5 g/s of air, kilopascals in 50 ms in a bellow of litres. The heights are no
  proof for the pressure: the paper model's deviation pressure keeps still beside a moving
  corner while the valve is closed.
* **body height** (``body_height_time_s``, default 0: off; 0.1 s where the height sensors'
  readings carry noise): one value for that long while the wheel height moved by
  ``height_motion_m`` (3 mm) meanwhile. Off by default because a noise-free reading of a well
  controlled body can keep still: on the paper plant, after a switch from backstepping to CFC
  or PPF at 2 s of the paper scenario, the body stayed within one wire step (10 um) for
  0.1 s beside a wheel that moved 3 mm (CFC cancels the suspension's forces with the paper
  plant's own model). With the physical corner's noise (0.1 mm) no fault-free run was flagged.
* **wheel height** (``wheel_height_time_s``, default 0: off): one value while the body height
  moved 3 mm. Off because it is no proof under active control: an active force can move the
  body without changing the force on the wheel, and on the noise-free paper plant LQR and
  sky-hook held the wheel within 10 um for 50 ms on bumps.

Measured (daemon core lock-step, 500 Hz): no fault-free run flagged by the pressure rule, of
704 on the noise-free paper plant with passive, proposed_road, LQR and sky-hook (built-in
suite, ``suite-random.toml``, random seeds 1217 and 1218), 384 there with backstepping, CFC,
PPF and the paper's proposed law (built-in and ``suite-random.toml``), and 436 on the physical
corner with the first four (its random, robustness, hills and long-wave suites, random seed
1217; the body rule at 0.1 s on too); the body rule at 0.1 s flagged none of the 704 paper
runs of the first four controllers either, but the CFC and PPF switches above. Rules tried and
left out flagged 27 of 384 paper runs: the body at 0.05 s (once, proposed_road's body on class
B at 10 m/s), the wheel rule, and a pressure rule that took the heights as proof (passive's
pressure). A corner at rest keeps every reading still, and nothing is flagged; a reading at the
edge of its DBC range is not judged (the range rules handle a saturated sensor). A sensor
coarser than the wire's 10 um without noise keeps still longer: raise the times for one.

A stuck reading makes the period's inputs invalid: the daemon goes SAFE (0 V) and comes back
through the ordinary recovery once the reading moves again; until it moves it stays stuck,
even where the proof is gone (a stuck pressure beside the SAFE state's closed valve: without
that the daemon re-engaged every 10 periods and the controller drove on the stuck reading
again for 50 ms each time). The class is pure: values in,
flags out, time counted in periods.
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
        body_height_time_s: how long the body height must keep one value (s); 0: not judged.
        wheel_height_time_s: the same for the wheel height (s).
        bellow_pressure_time_s: the same for the bellow pressure (s).
        height_motion_m: how far a height must have moved meanwhile to prove motion (m).
        valve_motion_v: the smallest valve voltage, applied throughout, that proves the
            pressure must move (V).
    """

    body_height_time_s: float = 0.0
    wheel_height_time_s: float = 0.0
    bellow_pressure_time_s: float = 0.05
    height_motion_m: float = 0.003
    valve_motion_v: float = 1.0

    @property
    def times_s(self) -> tuple[float, float, float]:
        """The three times in :data:`CHANNELS` order (s)."""
        return self.body_height_time_s, self.wheel_height_time_s, self.bellow_pressure_time_s

    @classmethod
    def from_table(cls, values: dict, prefix: str = "stuck_readings.",
                   source: str | None = None) -> StuckReadingSettings:
        """From a TOML table; unknown fields and out-of-range values are ConfigErrors."""
        bounds: dict[str, tuple[float | None, float | None]] = {
            "body_height_time_s": (0.0, 60.0),
            "wheel_height_time_s": (0.0, 60.0),
            "bellow_pressure_time_s": (0.0, 60.0),
            "height_motion_m": (1e-5, 1.0),
            "valve_motion_v": (0.01, 10.0),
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
        self._enabled = any(time_s > 0.0 for time_s in settings.times_s)
        self._periods = tuple(max(1, round(time_s / period_s)) if time_s > 0.0 else None
                              for time_s in settings.times_s)
        """Periods each reading must keep one value (``None``: not judged)."""
        self._motion = settings.height_motion_m
        self._valve_motion_v = settings.valve_motion_v
        self.reset()

    def reset(self) -> None:
        """Forget the history (the next reading of each channel starts its count)."""
        self._last: list[float | None] = [None, None, None]
        self._still = [0, 0, 0]
        """Consecutive periods each reading has kept its value."""
        self._low = [[0.0, 0.0, 0.0] for _ in CHANNELS]
        self._high = [[0.0, 0.0, 0.0] for _ in CHANNELS]
        """Per judged channel, the heights' range since it last changed."""
        self._open_still = 0
        """Consecutive periods the pressure kept its value with the valve held open."""
        self._latched = [False, False, False]
        """Readings found stuck that have not changed since: still stuck (a SAFE state's
        closed valve takes the pressure's proof away, not the fault)."""

    def update(self, body_height_m: float, wheel_height_m: float,
               bellow_pressure_pa: float, applied_voltage_v: float = 0.0
               ) -> tuple[bool, bool, bool]:
        """Take one period's readings (m, m, Pa) and the valve voltage applied since the
        previous one (V); return which of the readings are stuck."""
        if not self._enabled:
            return False, False, False
        if bellow_pressure_pa == self._last[2] and abs(applied_voltage_v) >= self._valve_motion_v:
            self._open_still += 1
        else:
            self._open_still = 0
        values = (body_height_m, wheel_height_m, bellow_pressure_pa)
        last, still, low, high = self._last, self._still, self._low, self._high
        latched = self._latched
        flags = [False, False, False]
        for channel in range(3):
            value = values[channel]
            low_of, high_of = low[channel], high[channel]
            if value != last[channel]:
                last[channel] = value
                still[channel] = 0
                low_of[:] = values
                high_of[:] = values
                latched[channel] = False
                continue
            still[channel] += 1
            periods = self._periods[channel]
            if periods is None:
                continue
            if latched[channel]:
                flags[channel] = True
                continue
            if channel == 2:  # the pressure: a valve held open must move it (module doc)
                flags[2] = (self._open_still >= periods
                            and self._limits[4] < value < self._limits[5])
                continue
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
            flags[channel] = (moved and still[channel] >= periods
                              and self._limits[2 * channel] < value
                              < self._limits[2 * channel + 1])
        if flags[0] or flags[1] or flags[2]:
            latched[:] = flags
        return flags[0], flags[1], flags[2]
