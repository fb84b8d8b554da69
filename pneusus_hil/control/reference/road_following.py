"""The road-following reference: a low-pass of the measured wheel height, exact for a held input.

``road_following`` (a departure from the paper; the package docstring says why) lets the body
follow the slow road undulation inside the rattle space and isolates it from the rest::

    x_d'' = w^2 (z_u + x_d,0 - x_d) - 2 damping w x_d',   w = 2 pi cutoff_hz

a second-order low-pass of the measured wheel height z_u = x3 (plus the constant offset
``desired_height_m``). Its state (x_d, x_d') is discretised exactly for a zero-order-hold input
(a closed form equal to ``scipy.signal.cont2discrete``, computed once at construction); x_d''
and x_d''' come from the filter's own state and its input, so nothing is differentiated
numerically. But x_d'' then holds the raw wheel height and x_d''' the measured wheel velocity
x4, each times w^2: the wheel-hop band (10-15 Hz) and the sensor noise pass into the
controllers' feed-forward (x_d'' into every backstepping law's x2c rate, from which the
command filter of ``proposed``/``cfc`` takes a rate again; x_d''' into the exact derivatives
of ``backstepping`` and ``ppf``; sky-hook and LQR use x_d and x_d' only).

With ``prefilter_cutoff_hz`` > 0 a first-order low-pass y' = w_p (z_u - y), w_p = 2 pi
prefilter_cutoff_hz, comes first and the second-order filter follows y instead of z_u: a
third-order filter with state (y, x_d, x_d'), discretised exactly for a held input as well
(``scipy.linalg.expm`` at construction, about 1 ms for the 25 tables of a schedule). Then
x_d'' = w^2 (y - x_d) - 2 damping w x_d' is a function of the filter state, and x_d''' =
w^2 (w_p (z_u - y) - x_d') - 2 damping w x_d'' takes the wheel height alone; the wheel
velocity is not used. Below the pre-filter's cut-off the reference is the second-order one;
above it x_d'' falls by one more order (at 12 Hz, 12 / prefilter_cutoff_hz times less wheel
hop).

Optionally (``high_cutoff_hz`` above ``cutoff_hz``) the road-following cut-off is scheduled on
the valve's demand: the fraction of periods with the command at its bound, low-passed with
``demand_time_constant_s``, moves the cut-off linearly from ``cutoff_hz`` (valve idle: the body
is held stiller, the best isolation) to ``high_cutoff_hz`` (saturated ``demand_full_fraction``
of the time or more: the body follows more of the road, so less is asked of the valve). The
filter is the exact ZOH discretisation at each of 25 cut-offs on that range, and the cut-off
in use moves continuously between them: a period's propagation and the derivative gains (w^2
and 2 damping w) are the linear blend of the two neighbouring tables', so x_d'' is continuous
in time. (Picking the nearest table made x_d'' step by about d(w^2) (y - x_d) whenever the
demand crossed to the next one; with the body 5-10 cm from the reference on a long road wave
that step was 0.1 m/s^2 in one period, and the x5 command filter's derivative of it saturated
the valve.) The jerk neglects the slow change of the cut-off.

With the *travel demand* (``travel_demand_full_m`` > 0, off by default) the filter's lag
behind its input joins the valve's demand: a period in which the mean of the signed lag
y - x_d (time constant ``travel_demand_mean_time_s``, 0.5 s) lies beyond
``travel_demand_start_m`` counts as that share of a saturated one, all of it from
``travel_demand_full_m`` on, so the cut-off rises while the road's level keeps moving away
from the reference (a hill, a long road wave) and the body follows it within the corner's
travel. The mean of the signed lag is the lag attenuated on a sine (a 1 Hz one to about
30 %: a 2 cm sine leaves the cut-off where it is, a 5 cm one takes it to 0.83 Hz, a 25 cm hill
to the schedule's top) and over a short bump, and the demand estimate's own seconds-long
smoothing lets mostly a lasting level change move the cut-off. Meant for a corner with bump
stops, where a lag beyond the travel is a hit on a stop (README, hills: the physical corner's
hills +30.0 -> +8.2 % against passive at 1 and 2 cm); on a plant without stops following
costs what it saves (the paper plant's hills +4.3 -> +13.8 %).

*Start* (``start``). After a reset or a bumpless start the filter starts on the present wheel
height at rest (``wheel``), so a body away from the road (the paper scenario's x1(0) = 5 cm,
an engagement in mid-ride) begins with all of that as its tracking error, which the controller
then removes at its own gains; or (``body``, ``proposed_road``'s default) x_d starts on the
body's measured height and velocity: the filter starts on the wheel as before, and the start
offset (o, o') = (x1 - x_d,0 - z_u, x2) is added to its samples, decaying as the free response
of o'' = -w_s^2 o - 2 damping w_s o', w_s = 2 pi ``start_cutoff_hz`` (exact, the table of the
ZOH discretisation with a zero input; its rates added to x_d's rates), dropped once below
0.1 um and 1 um/s. The tracking error starts at zero and the body returns to the road at the
filter's pace instead of the controller's. With ``start_cutoff_hz`` equal to the filter's
cut-off (0.5 Hz, the default) that is the filter started on the body while the cut-off stays
there; the offset is a state of its own so that its return does not follow the valve-demand
schedule and is no lag of the travel demand (the filter's own state still is the road's
lag). A faster return was measured and is worse (README, "Where the reference starts").
The controllers pass the body's height and velocity to every :meth:`Reference.step`; only the
first after a reset reads them.

*Beyond the widest funnel* (:meth:`RoadFollowingReference.keep_error_within`): the filter
shifts its heights so that the tracking error sits at the limit (its rates kept, so x_d'
does not jump) and then returns to the wheel at its own dynamics.
"""

from __future__ import annotations

import cmath
import math

from pneusus_hil.control.reference.base import ReferenceSample, reference_sample

Transition = tuple[tuple[float, float], tuple[float, float]]


def zoh_second_order(
    cutoff_hz: float, damping: float, period_s: float
) -> tuple[Transition, tuple[float, float]]:
    """Exact ZOH discretisation of x'' = w^2 (u - x) - 2 damping w x' with state (x, x').

    Closed form (the same matrices as ``scipy.signal.cont2discrete(..., method="zoh")``,
    checked by the tests, without its 15 ms per call): with A = [[0, 1], [-w^2, -2 d w]],
    q = w^2 (d^2 - 1) and s = sqrt(q), exp(A h) = exp(-d w h) (cosh(s h) I + sinh(s h)/s
    (A + d w I)) and the input vector is A^-1 (exp(A h) - I) [0, w^2]. Returns the
    transition matrix and the input vector as plain floats."""
    omega = 2.0 * math.pi * cutoff_hz
    h = period_s
    q = omega * omega * (damping * damping - 1.0)
    root = cmath.sqrt(q)
    if abs(root) * h < 1e-6:  # (nearly) critically damped: the series of cosh and sinh / s
        cosine, sine_over_root = 1.0 + 0.5 * q * h * h, h * (1.0 + q * h * h / 6.0)
    else:
        cosine = cmath.cosh(root * h).real
        sine_over_root = (cmath.sinh(root * h) / root).real
    decay = math.exp(-damping * omega * h)
    a11 = decay * (cosine + sine_over_root * damping * omega)
    a12 = decay * sine_over_root
    a21 = -decay * sine_over_root * omega * omega
    a22 = decay * (cosine - sine_over_root * damping * omega)
    b1 = -2.0 * damping * omega * a12 - (a22 - 1.0)
    b2 = omega * omega * a12
    return ((a11, a12), (a21, a22)), (b1, b2)


Transition3 = tuple[
    tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]
]


def zoh_third_order(
    cutoff_hz: float, damping: float, prefilter_cutoff_hz: float, period_s: float
) -> tuple[Transition3, tuple[float, float, float]]:
    """Exact ZOH discretisation of the pre-filtered low-pass with state (y, x, x').

    y' = w_p (u - y) and x'' = w^2 (y - x) - 2 damping w x', with w = 2 pi cutoff_hz and
    w_p = 2 pi prefilter_cutoff_hz (rad/s) and the input u (m) held over ``period_s`` (s).
    The matrices are the blocks of the exponential of the augmented matrix [[A, B], [0, 0]] h,
    which is what ``scipy.signal.cont2discrete(..., method="zoh")`` computes (the tests check
    it), in about 40 us rather than its 15 ms. Returns the transition matrix and the input
    vector as plain floats."""
    import numpy as np
    from scipy.linalg import expm

    omega = 2.0 * math.pi * cutoff_hz
    pole = 2.0 * math.pi * prefilter_cutoff_hz
    augmented = np.zeros((4, 4))
    augmented[0, 0], augmented[0, 3] = -pole, pole
    augmented[1, 2] = 1.0
    augmented[2, :3] = (omega * omega, -omega * omega, -2.0 * damping * omega)
    exponential = expm(augmented * period_s)
    rows = [tuple(float(value) for value in exponential[row, :3]) for row in range(3)]
    input_vector = tuple(float(exponential[row, 3]) for row in range(3))
    return (rows[0], rows[1], rows[2]), input_vector  # type: ignore[return-value]


def _propagate_2(
    table: tuple[Transition, tuple[float, float]], state: tuple[float, float, float]
) -> tuple[float, float]:
    """(x, x') after one period from ``state`` = (x, x', held input), by one exact table."""
    ((a11, a12), (a21, a22)), (b1, b2) = table
    height, velocity, held = state
    return (a11 * height + a12 * velocity + b1 * held, a21 * height + a22 * velocity + b2 * held)


def _propagate_3(
    table: tuple[Transition3, tuple[float, float, float]],
    state: tuple[float, float, float, float],
) -> tuple[float, float, float]:
    """(y, x, x') after one period from ``state`` = (y, x, x', held input), by one table."""
    ((a11, a12, a13), (a21, a22, a23), (a31, a32, a33)), (b1, b2, b3) = table
    prefiltered, height, velocity, held = state
    return (
        a11 * prefiltered + a12 * height + a13 * velocity + b1 * held,
        a21 * prefiltered + a22 * height + a23 * velocity + b2 * held,
        a31 * prefiltered + a32 * height + a33 * velocity + b3 * held,
    )


def _lerp(low: tuple[float, ...], high: tuple[float, ...], fraction: float) -> tuple[float, ...]:
    """``low`` moved ``fraction`` of the way to ``high``, element by element (two or three
    values, written out: this runs every period)."""
    if len(low) == 2:
        return (low[0] + fraction * (high[0] - low[0]), low[1] + fraction * (high[1] - low[1]))
    return (low[0] + fraction * (high[0] - low[0]), low[1] + fraction * (high[1] - low[1]),
            low[2] + fraction * (high[2] - low[2]))


class RoadFollowingReference:
    """Low-pass of the measured wheel height, exact ZOH discretisation: second order, or third
    with a first-order pre-filter (module docstring).

    Args:
        cutoff_hz: natural frequency w / (2 pi) in Hz (the low end when scheduled).
        damping: damping ratio (-).
        period_s: control period in s (the input is held over it).
        offset_m: constant added to the filtered wheel height (``desired_height_m``), m.
        high_cutoff_hz: if above ``cutoff_hz``, the cut-off follows the valve demand up to it.
        demand_time_constant_s: time constant of the demand estimate, s.
        demand_full_fraction: saturated fraction at which the cut-off is ``high_cutoff_hz``.
        prefilter_cutoff_hz: cut-off in Hz of the first-order pre-filter (fixed, not
            scheduled); 0: none (second order, x_d''' takes the wheel velocity).
        travel_demand_start_m, travel_demand_full_m, travel_demand_mean_time_s: the travel
            demand (:class:`ReferenceSettings`); ``travel_demand_full_m`` 0: none.

    The filter starts at the first measured wheel height with zero velocity (and the
    pre-filter on that height too), so engaging on a displaced wheel gives no step in x_d.
    """

    SCHEDULE_POINTS = 25

    def __init__(
        self,
        cutoff_hz: float,
        damping: float,
        period_s: float,
        offset_m: float = 0.0,
        high_cutoff_hz: float = 0.0,
        demand_time_constant_s: float = 3.0,
        demand_full_fraction: float = 0.5,
        prefilter_cutoff_hz: float = 0.0,
        travel_demand_start_m: float = 0.0,
        travel_demand_full_m: float = 0.0,
        travel_demand_mean_time_s: float = 0.5,
        start_on_body: bool = False,
        start_cutoff_hz: float = 0.5,
    ) -> None:
        if not (cutoff_hz > 0.0 and damping > 0.0 and period_s > 0.0):
            raise ValueError("the cut-off, the damping and the period must be positive")
        if not (demand_time_constant_s > 0.0 and 0.0 < demand_full_fraction <= 1.0):
            raise ValueError("the demand time constant and full fraction must be positive")
        if not (math.isfinite(prefilter_cutoff_hz) and prefilter_cutoff_hz >= 0.0):
            raise ValueError("the pre-filter cut-off may not be negative")
        self.damping = damping
        self.offset_m = offset_m
        self.prefilter_cutoff_hz = prefilter_cutoff_hz
        count = self.SCHEDULE_POINTS if high_cutoff_hz > cutoff_hz else 1
        self.cutoffs_hz = tuple(
            cutoff_hz + (high_cutoff_hz - cutoff_hz) * index / max(count - 1, 1)
            for index in range(count)
        )
        self._third_order = prefilter_cutoff_hz > 0.0
        self._tables: tuple[tuple[Transition, tuple[float, float]], ...] = ()
        self._tables_3: tuple[tuple[Transition3, tuple[float, float, float]], ...] = ()
        if self._third_order:
            self._tables_3 = tuple(
                zoh_third_order(f, damping, prefilter_cutoff_hz, period_s) for f in self.cutoffs_hz
            )
        else:
            self._tables = tuple(zoh_second_order(f, damping, period_s) for f in self.cutoffs_hz)
        self._prefilter_omega_rad_s = 2.0 * math.pi * prefilter_cutoff_hz
        # Per cut-off, the gains of x_d'' and x_d''': w^2 and 2 damping w (w as omega_rad_s).
        omegas = tuple(2.0 * math.pi * f for f in self.cutoffs_hz)
        self._derivative_gains = tuple((w * w, 2.0 * damping * w) for w in omegas)
        self._demand_smoothing = 1.0 - math.exp(-period_s / demand_time_constant_s)
        self._travel_demand = travel_demand_full_m > 0.0
        if self._travel_demand and not (0.0 <= travel_demand_start_m < travel_demand_full_m
                                        and travel_demand_mean_time_s > 0.0):
            raise ValueError("the travel demand needs 0 <= start < full and a positive time")
        self.travel_demand_start_m = travel_demand_start_m
        self.travel_demand_full_m = travel_demand_full_m
        self._lag_smoothing = 1.0 - math.exp(-period_s / travel_demand_mean_time_s)
        self.demand_full_fraction = demand_full_fraction
        self.start_on_body = start_on_body
        if not (math.isfinite(start_cutoff_hz) and start_cutoff_hz > 0.0):
            raise ValueError("the start's cut-off must be positive")
        self._start_table = zoh_second_order(start_cutoff_hz, damping, period_s)
        start_omega = 2.0 * math.pi * start_cutoff_hz
        self._start_gains = (start_omega * start_omega, 2.0 * damping * start_omega)
        self.reset()

    @property
    def order(self) -> int:
        """The filter's order: 2, or 3 with the pre-filter."""
        return 3 if self._third_order else 2

    @property
    def cutoff_hz(self) -> float:
        """The cut-off in use, Hz (between two tables' when scheduled)."""
        low = self.cutoffs_hz[self._index]
        if self._fraction == 0.0:
            return low
        return low + self._fraction * (self.cutoffs_hz[self._index + 1] - low)

    @property
    def omega_rad_s(self) -> float:
        """The natural frequency in use, rad/s."""
        return 2.0 * math.pi * self.cutoff_hz

    def reset(self) -> None:
        """Forget the state; the next step starts on the measured wheel height."""
        self.warm_reset()
        self.demand = 0.0
        self._index = 0
        self._fraction = 0.0

    def warm_reset(self) -> None:
        """The next step starts on the measured wheel height with zero rate (the pre-filter on
        that height too); the valve-demand estimate and the cut-off it schedules are kept."""
        self._prefiltered_m = 0.0
        self._height_m = 0.0
        self._velocity_m_s = 0.0
        self._initialised = False
        self._held_input_m = 0.0
        self._held_velocity_m_s = 0.0
        self.mean_lag_m = 0.0
        self.shifts = 0
        self._start_offset_m = 0.0
        self._start_offset_rate_m_s = 0.0

    def observe_command(self, saturated: bool) -> None:
        """Update the valve-demand estimate (fraction of periods at the bound, low-passed;
        with the travel demand, a period counts as that share of saturated by the lag)."""
        level = float(saturated)
        if self._travel_demand and self._initialised:
            level = max(level, self._travel_level())
        self.demand += self._demand_smoothing * (level - self.demand)

    def _travel_level(self) -> float:
        """Update the mean signed lag y - x_d (m) and return the share of a saturated period
        it counts as: 0 up to ``travel_demand_start_m``, 1 from ``travel_demand_full_m``."""
        held = self._prefiltered_m if self._third_order else self._held_input_m
        self.mean_lag_m += self._lag_smoothing * ((held - self._height_m) - self.mean_lag_m)
        lag, start = abs(self.mean_lag_m), self.travel_demand_start_m
        if lag <= start:
            return 0.0
        return min(1.0, (lag - start) / (self.travel_demand_full_m - start))

    def step(
        self, t_s: float, wheel_height_m: float, wheel_velocity_m_s: float,
        body_height_m: float = math.nan, body_velocity_m_s: float = 0.0,
    ) -> ReferenceSample:
        """Advance the filter over the last period (ZOH of the previous input) and sample it.

        The wheel velocity (m/s) is used by the second-order filter's x_d''' only, the body's
        height and velocity (m, m/s) by the first step after a reset if it starts on the body."""
        if self._third_order:
            return self._step_third_order(wheel_height_m, body_height_m, body_velocity_m_s)
        if not self._initialised:
            self._start(wheel_height_m, body_height_m, body_velocity_m_s)
        else:
            state = (self._height_m, self._velocity_m_s, self._held_input_m)
            moved: tuple[float, ...] = _propagate_2(self._tables[self._index], state)
            if self._fraction:  # between two tables: the blend of their propagations
                moved = _lerp(moved, _propagate_2(self._tables[self._index + 1], state),
                              self._fraction)
            self._height_m, self._velocity_m_s = moved
            if self._start_offset_m or self._start_offset_rate_m_s:
                self._decay_start_offset()
        self._held_input_m = wheel_height_m
        self._held_velocity_m_s = wheel_velocity_m_s
        self._schedule()
        return self._sample_second_order()

    def _sample_second_order(self) -> ReferenceSample:
        """The second-order filter's sample from its state and the held wheel height and
        velocity."""
        omega_squared, two_damping_omega = self._gains()
        velocity = self._velocity_m_s
        acceleration = omega_squared * (self._held_input_m - self._height_m) - (
            two_damping_omega * velocity
        )
        jerk = omega_squared * (self._held_velocity_m_s - velocity) - (
            two_damping_omega * acceleration
        )
        sample = reference_sample(self.offset_m + self._height_m, velocity, acceleration, jerk)
        if self._start_offset_m or self._start_offset_rate_m_s:
            return self._with_start_offset(sample)
        return sample

    def keep_error_within(
        self, body_height_m: float, sample: ReferenceSample, lower_m: float, upper_m: float
    ) -> ReferenceSample:
        """Shift the filter's heights (x_d and the pre-filter's, its rates kept) so that
        body_height_m - x_d lies in [lower_m, upper_m] (m): the reference re-plans as if the
        road were that much higher or lower, and then decays back to the wheel at its own
        dynamics. ``sample`` is this period's (from :meth:`step`); counted in ``shifts``."""
        error = body_height_m - sample.height_m
        if lower_m <= error <= upper_m:
            return sample
        shift = error - (upper_m if error > upper_m else lower_m)
        self._height_m += shift
        self._prefiltered_m += shift
        self.shifts += 1
        if self._third_order:
            return self._sample_third_order()
        return self._sample_second_order()

    def _schedule(self) -> None:
        """Set the cut-off for the sample and the next period from the valve demand: the
        table below it and the fraction of the way to the next one."""
        count = len(self.cutoffs_hz)
        if count > 1:
            level = min(1.0, self.demand / self.demand_full_fraction) * (count - 1)
            index = min(int(level), count - 2)
            self._index = index
            self._fraction = level - index

    def _gains(self) -> tuple[float, float]:
        """w^2 and 2 damping w of the cut-off in use (blended between two tables)."""
        low = self._derivative_gains[self._index]
        if not self._fraction:
            return low
        return _lerp(low, self._derivative_gains[self._index + 1], self._fraction)  # type: ignore[return-value]

    def _start(self, wheel_height_m: float, body_height_m: float,
               body_velocity_m_s: float) -> None:
        """The first step's state: the pre-filter on the wheel height (m); x_d on it at rest,
        or with ``start_on_body`` and a finite body height on the body's height and velocity
        (m, m/s; a non-finite velocity counts as 0)."""
        self._prefiltered_m = wheel_height_m
        self._height_m = wheel_height_m
        self._velocity_m_s = 0.0
        self._initialised = True
        if self.start_on_body and math.isfinite(body_height_m):
            self._start_offset_m = body_height_m - self.offset_m - wheel_height_m
            if math.isfinite(body_velocity_m_s):
                self._start_offset_rate_m_s = body_velocity_m_s

    def _decay_start_offset(self) -> None:
        """One period of the start offset's free response (at ``start_cutoff_hz``); below
        0.1 um and 1 um/s it is dropped."""
        offset, rate = _propagate_2(
            self._start_table, (self._start_offset_m, self._start_offset_rate_m_s, 0.0))
        if abs(offset) < 1e-7 and abs(rate) < 1e-6:
            offset = rate = 0.0
        self._start_offset_m, self._start_offset_rate_m_s = offset, rate

    def _with_start_offset(self, sample: ReferenceSample) -> ReferenceSample:
        """``sample`` plus the start offset and its three rates."""
        offset, rate = self._start_offset_m, self._start_offset_rate_m_s
        omega_squared, two_damping_omega = self._start_gains
        acceleration = -omega_squared * offset - two_damping_omega * rate
        jerk = -omega_squared * rate - two_damping_omega * acceleration
        return reference_sample(sample.height_m + offset, sample.velocity_m_s + rate,
                               sample.acceleration_m_s2 + acceleration,
                               sample.jerk_m_s3 + jerk)

    def _step_third_order(self, wheel_height_m: float, body_height_m: float,
                          body_velocity_m_s: float) -> ReferenceSample:
        """The step with the pre-filter: x_d'' from the state, x_d''' from the wheel height
        (the pre-filter's rate w_p (z_u - y) with the new input, held over the next period)."""
        if not self._initialised:
            self._start(wheel_height_m, body_height_m, body_velocity_m_s)
        else:
            state = (self._prefiltered_m, self._height_m, self._velocity_m_s, self._held_input_m)
            moved3: tuple[float, ...] = _propagate_3(self._tables_3[self._index], state)
            if self._fraction:  # between two tables: the blend of their propagations
                moved3 = _lerp(moved3, _propagate_3(self._tables_3[self._index + 1], state),
                               self._fraction)
            self._prefiltered_m, self._height_m, self._velocity_m_s = moved3
            if self._start_offset_m or self._start_offset_rate_m_s:
                self._decay_start_offset()
        self._held_input_m = wheel_height_m
        self._schedule()
        return self._sample_third_order()

    def _sample_third_order(self) -> ReferenceSample:
        """The pre-filtered filter's sample from its state and the held wheel height."""
        omega_squared, two_damping_omega = self._gains()
        prefiltered, velocity = self._prefiltered_m, self._velocity_m_s
        acceleration = omega_squared * (prefiltered - self._height_m) - (
            two_damping_omega * velocity
        )
        prefiltered_rate = self._prefilter_omega_rad_s * (self._held_input_m - prefiltered)
        jerk = omega_squared * (prefiltered_rate - velocity) - two_damping_omega * acceleration
        sample = reference_sample(self.offset_m + self._height_m, velocity, acceleration, jerk)
        if self._start_offset_m or self._start_offset_rate_m_s:
            return self._with_start_offset(sample)
        return sample
