"""The desired body height x_d(t) and its derivatives, for every controller.

The paper regulates the body to a constant x_d (``zero``: ``desired_height_m``, 0 m by default).
On a real road that asks the body to stand still in space while the road moves centimetres at
low frequency, which the valve cannot deliver (CONTROL_NOTES, rough roads). ``road_following``
(a departure from the paper) lets the body follow the slow road undulation inside the rattle
space and isolates it from the rest: a low-pass of the measured wheel height
(:mod:`~pneusus_hil.control.reference.road_following`, whose docstring has the filter, its
schedule, its travel demand and where it starts). ``sine`` is a test reference.

A reference is stepped once per control period with the time since engagement and the measured
wheel height and velocity; it returns a :class:`ReferenceSample`, and is told after the step
whether the command saturated. On a bumpless start of its controller
(:meth:`Reference.warm_reset`) the road-following filter restarts as after a reset
(:mod:`~pneusus_hil.control.reference.road_following`, "Start"), but keeps its valve-demand
estimate (and so its scheduled cut-off): that is what it learned of the road, and it stays
valid over a SAFE episode or a controller switch.

A funnel controller whose body is further from x_d than its widest funnel holds
(:meth:`~pneusus_hil.control.funnel.PpfFrontEnd.keep_reference_within`) asks the reference to move
(:meth:`Reference.keep_error_within`): the road-following filter shifts its heights so that the
error sits at that limit (its rates kept, so x_d' does not jump) and then returns to the wheel
at its own dynamics; constant and sine references never move.

Controllers that take derivatives of closed-form virtual controls along the dynamics
extrapolate the sample in time (:meth:`ReferenceSample.at`), exact up to the jerk.

The package: :mod:`~pneusus_hil.control.reference.base` (the settings, the sample and the
interface), :mod:`~pneusus_hil.control.reference.simple` (constant and sine),
:mod:`~pneusus_hil.control.reference.road_following`, and :func:`make_reference` here.
"""

from __future__ import annotations

from pneusus_hil.control.reference.base import (
    REFERENCE_KINDS,
    REFERENCE_STARTS,
    Reference,
    ReferenceSample,
    ReferenceSettings,
)
from pneusus_hil.control.reference.road_following import (
    RoadFollowingReference,
    zoh_second_order,
    zoh_third_order,
)
from pneusus_hil.control.reference.simple import ConstantReference, SineReference

__all__ = [
    "REFERENCE_KINDS",
    "REFERENCE_STARTS",
    "ConstantReference",
    "Reference",
    "ReferenceSample",
    "ReferenceSettings",
    "RoadFollowingReference",
    "SineReference",
    "make_reference",
    "zoh_second_order",
    "zoh_third_order",
]


def make_reference(
    settings: ReferenceSettings, desired_height_m: float, period_s: float
) -> Reference:
    """The reference generator ``settings`` describe, around ``desired_height_m`` (m)."""
    if settings.kind == "road_following":
        return RoadFollowingReference(
            settings.cutoff_hz,
            settings.damping,
            period_s,
            desired_height_m,
            settings.high_cutoff_hz,
            settings.demand_time_constant_s,
            settings.demand_full_fraction,
            settings.prefilter_cutoff_hz,
            settings.travel_demand_start_m,
            settings.travel_demand_full_m,
            settings.travel_demand_mean_time_s,
            settings.start == "body",
            settings.start_cutoff_hz,
        )
    if settings.kind == "sine":
        return SineReference(
            desired_height_m, settings.sine_amplitude_m, settings.sine_frequency_hz
        )
    return ConstantReference(desired_height_m)
