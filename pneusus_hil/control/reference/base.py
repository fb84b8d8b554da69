"""What every reference shares: its settings, the sample it returns and its interface.

The settings (:class:`ReferenceSettings`) select and shape the reference
(:func:`pneusus_hil.control.reference.make_reference`); a step returns a
:class:`ReferenceSample` (x_d and its first three derivatives); :class:`Reference` is the
interface the controllers step (the package docstring has the protocol).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from mypy_extensions import mypyc_attr

REFERENCE_KINDS: tuple[str, ...] = ("zero", "road_following", "sine")
#: Where the road-following filter starts (``start``): on the wheel height at rest, or on the
#: body's height and velocity.
REFERENCE_STARTS: tuple[str, ...] = ("wheel", "body")


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class ReferenceSettings:
    """How x_d(t) is formed (SI).

    Attributes:
        kind: ``zero`` (the paper: x_d = desired_height_m, constant), ``road_following``
            (low-pass of the measured wheel height, a departure from the paper) or ``sine``
            (a test reference around desired_height_m).
        cutoff_hz: natural frequency of the road-following low-pass in Hz (its low end when
            scheduled).
        damping: damping ratio of the road-following low-pass (-).
        sine_amplitude_m: amplitude of the ``sine`` reference in m.
        sine_frequency_hz: frequency of the ``sine`` reference in Hz.
        high_cutoff_hz: road-following cut-off in Hz when the valve is saturated
            ``demand_full_fraction`` of the time; 0 (or not above ``cutoff_hz``) keeps the
            cut-off fixed.
        demand_time_constant_s: time constant in s of the valve-demand estimate.
        demand_full_fraction: saturated fraction (-) at which the cut-off reaches
            ``high_cutoff_hz``.
        prefilter_cutoff_hz: cut-off in Hz of a first-order low-pass of the wheel height
            ahead of the road-following filter (then third order: x_d'' a function of the
            filter state, x_d''' of the wheel height alone); 0: none, the second-order filter
            whose x_d''' takes the wheel velocity.
        travel_demand_start_m: the mean lag |y - x_d| (m) of the filter behind its input from
            which the lag, like a saturated valve, raises the scheduled cut-off (the travel
            demand, module docstring; needs ``high_cutoff_hz``).
        travel_demand_full_m: the mean lag (m) at which it counts as a valve saturated all of
            the time; 0: no travel demand.
        travel_demand_mean_time_s: the time constant (s) of the lag's mean.
        start: where the road-following filter starts after a reset or a bumpless start:
            ``wheel`` (on the wheel height, at rest) or ``body`` (on the body's measured
            height and velocity, so the tracking error starts at zero and the body returns to
            the road at the filter's own dynamics; module docstring, "Start").
        start_cutoff_hz: natural frequency in Hz at which a body start's offset from the
            wheel decays (with the filter's ``damping``: critically damped at 1).
    """

    kind: str = "zero"
    cutoff_hz: float = 1.0
    damping: float = 0.7
    sine_amplitude_m: float = 0.01
    sine_frequency_hz: float = 0.5
    high_cutoff_hz: float = 0.0
    demand_time_constant_s: float = 3.0
    demand_full_fraction: float = 0.5
    prefilter_cutoff_hz: float = 0.0
    travel_demand_start_m: float = 0.0
    travel_demand_full_m: float = 0.0
    travel_demand_mean_time_s: float = 0.5
    start: str = "wheel"
    start_cutoff_hz: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ValueError(
                f"the reference kind must be one of {', '.join(REFERENCE_KINDS)}, not {self.kind!r}"
            )
        if self.start not in REFERENCE_STARTS:
            raise ValueError(
                f"the reference start must be one of {', '.join(REFERENCE_STARTS)}, "
                f"not {self.start!r}"
            )
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0.0):
            raise ValueError(f"the reference cut-off must be positive, not {self.cutoff_hz!r} Hz")
        if not (math.isfinite(self.damping) and self.damping > 0.0):
            raise ValueError(f"the reference damping must be positive, not {self.damping!r}")
        if not (math.isfinite(self.sine_frequency_hz) and self.sine_frequency_hz >= 0.0):
            raise ValueError(
                f"the sine frequency may not be negative, not {self.sine_frequency_hz!r} Hz"
            )
        if not math.isfinite(self.sine_amplitude_m):
            raise ValueError(f"the sine amplitude must be finite, not {self.sine_amplitude_m!r}")
        if not (math.isfinite(self.high_cutoff_hz) and self.high_cutoff_hz >= 0.0):
            raise ValueError(f"the high cut-off may not be negative, not {self.high_cutoff_hz!r}")
        if not (math.isfinite(self.demand_time_constant_s) and self.demand_time_constant_s > 0):
            raise ValueError(
                f"the demand time constant must be positive, not {self.demand_time_constant_s!r}"
            )
        if not 0.0 < self.demand_full_fraction <= 1.0:
            raise ValueError(
                f"the full-demand fraction must lie in (0, 1], not {self.demand_full_fraction!r}"
            )
        if not (math.isfinite(self.start_cutoff_hz) and self.start_cutoff_hz > 0.0):
            raise ValueError(
                f"the start's cut-off must be positive, not {self.start_cutoff_hz!r} Hz"
            )
        if not (math.isfinite(self.prefilter_cutoff_hz) and self.prefilter_cutoff_hz >= 0.0):
            raise ValueError(
                f"the pre-filter cut-off may not be negative, not {self.prefilter_cutoff_hz!r} Hz"
            )
        if self.travel_demand_full_m != 0.0 and not (
                0.0 <= self.travel_demand_start_m < self.travel_demand_full_m < math.inf):
            raise ValueError(
                "the travel demand's lags must satisfy 0 <= travel_demand_start_m < "
                f"travel_demand_full_m, not {self.travel_demand_start_m!r} m and "
                f"{self.travel_demand_full_m!r} m"
            )
        if not (math.isfinite(self.travel_demand_mean_time_s)
                and self.travel_demand_mean_time_s > 0.0):
            raise ValueError(
                "the travel demand's time constant must be positive, not "
                f"{self.travel_demand_mean_time_s!r} s"
            )


class ReferenceSample(NamedTuple):
    """x_d and its first three time derivatives at one instant (m, m/s, m/s^2, m/s^3).

    Immutable (a named tuple: the references make one a step and the backstepping laws one per
    extrapolation, several times cheaper to build than a frozen dataclass)."""

    height_m: float = 0.0
    velocity_m_s: float = 0.0
    acceleration_m_s2: float = 0.0
    jerk_m_s3: float = 0.0

    def at(self, offset_s: float) -> ReferenceSample:
        """The sample ``offset_s`` later, extrapolated with constant jerk (exact for a cubic)."""
        if offset_s == 0.0:
            return self
        h = offset_s
        jerk = self.jerk_m_s3
        acceleration = self.acceleration_m_s2 + h * jerk
        velocity = self.velocity_m_s + h * (self.acceleration_m_s2 + 0.5 * h * jerk)
        height = self.height_m + h * (
            self.velocity_m_s + h * (0.5 * self.acceleration_m_s2 + h * jerk / 6.0)
        )
        return reference_sample(height, velocity, acceleration, jerk)


_new_tuple = tuple.__new__


def reference_sample(height_m: float, velocity_m_s: float, acceleration_m_s2: float,
                     jerk_m_s3: float) -> ReferenceSample:
    """``ReferenceSample(height_m, velocity_m_s, acceleration_m_s2, jerk_m_s3)`` without the
    named tuple's Python-level ``__new__`` (the references and the backstepping laws make
    several a step)."""
    return _new_tuple(ReferenceSample, (height_m, velocity_m_s, acceleration_m_s2, jerk_m_s3))


class Reference(Protocol):
    """A reference generator stepped once per control period."""

    def reset(self) -> None:
        """Forget the state; the next step starts afresh."""
        ...

    def warm_reset(self) -> None:
        """Bumpless start: the next step starts afresh, learned settings are kept."""
        ...

    def step(
        self, t_s: float, wheel_height_m: float, wheel_velocity_m_s: float,
        body_height_m: float = math.nan, body_velocity_m_s: float = 0.0,
    ) -> ReferenceSample:
        """x_d at ``t_s`` (time since engagement, s) from the measured wheel height and
        velocity (m, m/s); the body's (m, m/s) for a filter that starts on the body."""
        ...

    def observe_command(self, saturated: bool) -> None:
        """Told once per period, after the step, whether the valve command was at its bound."""
        ...

    def keep_error_within(
        self, body_height_m: float, sample: ReferenceSample, lower_m: float, upper_m: float
    ) -> ReferenceSample:
        """``sample`` (this period's) moved, if the reference can move, so that the tracking
        error body_height_m - x_d lies in [lower_m, upper_m] (m); else ``sample`` itself."""
        ...
