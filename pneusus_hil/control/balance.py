"""The ride-height balance of the valve command, for the road-ready controllers.

A departure from the paper, whose valve moves air at k_v u both ways. A real valve does not: it
fills from the supply and vents to the atmosphere through orifices whose flow follows the
pressure ratio (ISO 6358), so at a light load, with a low bellow pressure, venting is much
weaker than filling. On the physical corner at 420 kg (supply 8 bar) the exhaust passes about
12 % of the flow the controllers assume, 52 % at 550 kg, 79 % at 650 kg. A law that is
symmetric in u and saturates both ways on a rough road then pumps air into the bellow: measured
(ISO D at 30 m/s, 420 kg, proposed_road, full state) the bellow held 2.5-3.0 g of air against
passive's 1.77 g within the first second, the body rode 15 mm higher than passive's (mean
deflection +22 mm), on its rebound stop 22 % of the time against 15 %, and the ride was 11 %
worse than passive's although the law asked for venting 72 % of the time (mean -4.2 V).
Nothing in the law sees this: its error to the road-following reference holds the reference's
lag on long road waves as well, and the same balance on that error cost up to 17 points on
class D (the 45-corner load grid: -32.8 -> -16.0 % at 650 kg).

The balance: the suspension deflection x1 - x3 (m, extension positive) low-passed with
``time_constant_s``; while that mean is more than ``start_m`` above the ride height the
controllers aim at (``target_m``: ``desired_height_m``, the offset of every reference, 0 m
by default, the design's static height) and the bellow is above its static pressure, a
filling command is scaled down linearly to 0 over ``width_m`` further, and while the mean is
more than ``start_m`` below it, a venting command likewise. Venting from a corner that rides
high, and filling one that rides low, are never touched, so the law's own authority to return
is kept. With the defaults (1 s, 1 cm, 1 cm)
it does not act on a corner that rides at its height on average: the deflection's fast part
averages out, and the slow part of a long road wave or a ramp is what the road-following
reference plans for. A raised or lowered ride height (``desired_height_m``) moves the band
with it (without the target, a 3 cm raised physical corner settled 14-17 mm up instead of
22-29 mm).

The controllers apply it to the saturated law, before their pressure guard
(:class:`~pneusus_hil.control.base.PressureGuard`), which keeps the last word: applied after
it, the balance scaled down the guard's collapse recovery (a fill at the bound where the
design model's suspension has lost its stiffness) on a corner riding high, and the paper
plant collapsed on class E samples at 20-28 m/s where it had not (`sweep-robustness.toml`:
sky-hook 5 runs, LQR 2, proposed_road 1). Before the guard it still held back the fills of
a corner riding high with its bellow below static pressure, which deepened the next
compression's low pressure (4 runs collapsed); so filling is held back only while the bellow
is above its static pressure, where a valve that vents less than it fills has pumped it up.

Stepping it is pure: :meth:`DeflectionBalance.apply` takes the period's deflection and the
command; :meth:`DeflectionBalance.reset` starts the mean at the target (a plain reset) or at a
given deflection. The controllers keep the mean over a bumpless start (an outage or a switch:
with the valve shut the corner's air, and so its mean height, stays where it was); starting it
at the measured deflection made the daemon's first engagement on the paper scenario's 5 cm
start hold back filling for its first second and moved sky-hook's state at 2 s enough that a
switch out of it swung e1 by 9-13 mm instead of 1.4-1.7 mm.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pneusus_hil.control.parameters import ControllerParameters


class DeflectionBalance:
    """Scales down the command that moves a corner's mean ride height further off (module
    docstring).

    Args:
        time_constant_s: the mean deflection's first-order time constant in s; 0 turns the
            balance off (every command passes unchanged).
        start_m: mean deflection (m, >= 0) beyond which the command away from the design
            height is scaled down.
        width_m: the further mean deflection (m, > 0) over which the scale falls from 1 to 0.
        period_s: the control period in s.
        target_m: the deflection (m) the controllers aim at on average, the centre of the
            band (``desired_height_m``; 0 m is the design's static height).
    """

    def __init__(
        self,
        time_constant_s: float,
        start_m: float,
        width_m: float,
        period_s: float,
        target_m: float = 0.0,
    ) -> None:
        if not (time_constant_s >= 0.0 and width_m > 0.0 and start_m >= 0.0 and period_s > 0.0):
            raise ValueError(
                "the deflection balance needs a time constant >= 0, a start >= 0 and a positive "
                f"width and period, not {time_constant_s!r} s, {start_m!r} m, {width_m!r} m, "
                f"{period_s!r} s"
            )
        self.time_constant_s = time_constant_s
        self.start_m = start_m
        self.width_m = width_m
        self.target_m = target_m
        self.enabled = time_constant_s > 0.0
        # Exact step of the mean for a deflection held over the period:
        # m += (1 - exp(-dt / tau)) (d - m).
        self._gain = -math.expm1(-period_s / time_constant_s) if self.enabled else 0.0
        self.mean_deflection_m = target_m

    @classmethod
    def off(cls, period_s: float) -> DeflectionBalance:
        """A balance that never acts (a controller without one: every command passes)."""
        return cls(0.0, 0.0, 1.0, period_s)

    def reset(self, deflection_m: float | None = None) -> None:
        """Start the mean at ``deflection_m`` (m; None or a non-finite value: the target)."""
        self.mean_deflection_m = (
            deflection_m if deflection_m is not None and math.isfinite(deflection_m)
            else self.target_m)

    def apply(self, voltage_v: float, deflection_m: float, pressure_pa: float = 0.0) -> float:
        """The command (V) for the law's ``voltage_v`` (V) after this period's suspension
        deflection ``deflection_m`` (m, x1 - x3) has updated the mean (a non-finite one does
        not). Filling is held back only while the bellow pressure deviation ``pressure_pa``
        (Pa, from the static pressure the controllers assume) is above 0: a bellow below its
        static pressure has not been pumped up."""
        if not self.enabled:
            return voltage_v
        if math.isfinite(deflection_m):
            self.mean_deflection_m += self._gain * (deflection_m - self.mean_deflection_m)
        mean_m = self.mean_deflection_m - self.target_m
        if voltage_v > 0.0:
            if not pressure_pa > 0.0:
                return voltage_v
            beyond_m = mean_m - self.start_m  # riding high, bellow full: do not fill further
        elif voltage_v < 0.0:
            beyond_m = -mean_m - self.start_m  # riding low: do not vent further
        else:
            return voltage_v
        if beyond_m <= 0.0:
            return voltage_v
        return voltage_v * max(0.0, 1.0 - beyond_m / self.width_m)


def deflection_balance(parameters: ControllerParameters, period_s: float) -> DeflectionBalance:
    """The balance the parameters configure (``deflection_balance_*``), at ``period_s`` (s)."""
    return DeflectionBalance(
        parameters.deflection_balance_time_constant_s,
        parameters.deflection_balance_start_m,
        parameters.deflection_balance_width_m,
        period_s,
        parameters.desired_height_m,
    )
