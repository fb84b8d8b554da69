"""Body and wheel velocity from the measured heights: a steady-state Kalman filter per height.

Why a Kalman filter and not a Levant differentiator
---------------------------------------------------
The heights arrive quantised (0.1 mm steps on the bus) and possibly noisy, at 200 to 1000 Hz.
A linear filter has a delay and a noise gain that can be computed in closed form and checked
against the acceptance bound, costs a dozen float operations per sample and has no chattering
or discretisation trap (the forward-Euler Levant step is one, see CONTROL_NOTES.md). The
Levant differentiator's advantage, finite-time exactness for signals with a bounded second
derivative, is lost anyway to the quantisation noise.

Model and tuning
----------------
Each height is an independent constant-acceleration model, state (height, velocity,
acceleration), driven by white jerk of power spectral density ``jerk_psd_m2_s5`` and measured
with the error variance ``height_resolution_m**2 / 12 + height_noise_m**2`` (uniform
quantisation plus white sensor noise). The steady-state gain comes from the discrete algebraic
Riccati equation (``scipy.linalg.solve_discrete_are``), solved once per distinct sample period
in the scaled coordinates (height, velocity T, acceleration T^2) where it depends on the one
tracking index q T^5 / r only; each step then runs the fixed gain on plain floats.

Defaults: body jerk PSD 1 m^2/s^5, wheel 100 m^2/s^5 (the wheel hops at about 8 Hz). They
were chosen by sweeping the PSD over decades on the paper scenario with 0.1 mm quantisation, in
open loop and in a closed loop (a linear state feedback on the estimates): 1 minimised the body
error in both at 1000, 500 and 200 Hz; 10 nearly doubled the valve-command chatter and gave
5.0-5.4 % error in the closed loop; 0.3 was worse again (lag). For the wheel, 100 balances
noise against lag at the wheel hop. What the defaults give with 0.1 mm steps (noise = velocity
error from white quantisation noise; delay = phase lag of the estimated velocity behind the
true one divided by the angular frequency; settling = time for a velocity step to be within
2 %):

    axis   rate     noise      delay 1 Hz   gain, delay 8 Hz   settling
    body   1000 Hz  1.1 mm/s   0.10 ms      1.37, 4.7 ms       79 ms
    body    500 Hz  1.3 mm/s   0.14 ms      1.43, 6.1 ms       88 ms
    body    200 Hz  1.6 mm/s   0.19 ms      1.49, 8.3 ms       100 ms
    wheel  1000 Hz  3.5 mm/s   0.01 ms      1.09, 0.6 ms       36 ms
    wheel   500 Hz  4.0 mm/s   0.01 ms      1.10, 0.7 ms       40 ms
    wheel   200 Hz  4.6 mm/s   0.02 ms      1.12, 0.9 ms       45 ms

The body's content near the wheel hop is small, so its peaking there costs little; raise the
body PSD for a faster body loop, at the price of noise. The filter state starts at the first
valid sample with zero velocity and acceleration (the paper's initial state is at rest) and is
reported as settled after ``settling_time_s`` (0.1 s, the body's settling time).

Invalid input
-------------
A height that is not finite, outside ``+-maximum_abs_height_m`` or, once the axis has settled,
further than the innovation bound from the prediction is rejected (before it has settled the
prediction itself may be that far off, starting from rest): that axis holds its estimate (no
prediction, no update) and the elapsed time is accumulated. The next accepted sample predicts
over the whole gap; after a gap longer than ``maximum_gap_s`` the axis restarts from that
sample instead (velocity 0, settled again only after ``settling_time_s``). A rejected sample
that the next one confirms was real motion the constant-acceleration prediction could not
follow, not a spike: if the last accepted sample, the rejected one and the next one, each one
period apart, lie on a path whose second difference is within the innovation bound (a
bounded acceleration), the axis re-acquires on them (height the newest sample, velocity and
acceleration their differences) and stays settled; a lasting jump of the reading (a sensor
fault: its second difference is the jump) still waits for the gap limit. Without that, a hold
extrapolates the last velocity and acceleration into a growing miss: on the physical corner at
200 Hz, the wheel turning on the crest of a 12 cm x 1 m bump at 25 m/s missed a prediction by
2.1 cm and the next nine samples by up to 38 cm, until the gap limit; the daemon went SAFE for
150 ms ("sensor frames invalid"), with every controller, passive included.

The innovation bound is ``maximum_innovation_m`` or, where it is larger,
``maximum_acceleration_m_s2 * dt_s**2``: a constant-acceleration prediction one period ahead
misses a motion whose acceleration changes by up to twice that limit by at most that much, and
so does the second difference of three samples on it. The fixed 2 cm alone holds only at fast
rates: at 50 Hz the wheel of the physical corner on a 7.5 cm hump at 35 m/s (wheel
acceleration up to 167 m/s^2, 1 kHz) missed a three-sample extrapolation by 4.4 cm, both samples
were rejected and the daemon went SAFE for 0.3 s with every controller (lock-step,
``scenarios/suite-random-physical.toml`` ``r06-hump``); at 100 Hz the worst miss on those 30
roads was 1.1 cm. With the default 200 m/s^2 (20 g, a wheel's on rough roads) the fixed bound
decides at 100 Hz and faster, so those rates behave as before; at 50 Hz the bound is 8 cm.
A sample period
``dt_s`` that is not finite or below ``minimum_dt_s`` rejects both samples. The estimate is
finite whatever is passed in.

The class is pure: no clock, no I/O; ``dt_s`` is the sensor sample period (pass multiples of
the nominal period when samples were lost, not wall-clock jitter: every distinct value costs a
Riccati solution, cached per microsecond of ``dt_s``, at most ``GAIN_CACHE_SIZE`` entries).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from mypy_extensions import mypyc_attr
from scipy.linalg import solve_discrete_are

from pneusus_hil.config import replace_numbers
from pneusus_hil.errors import ConfigError

GAIN_CACHE_SIZE = 16
"""Most distinct sample periods whose gains are kept per axis."""


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class VelocityEstimatorSettings:
    """Tuning and plausibility limits of :class:`VelocityEstimator`, all SI.

    Attributes:
        height_resolution_m: effective quantisation step of the heights: the coarser of the
            sensor's step and the DBC factor (1e-5 m). The default 0.1 mm is the sensor of the
            paper-scenario acceptance test; with 10 um heights, 1e-5 is the honest value.
        height_noise_m: standard deviation of white sensor noise on top of the quantisation.
        body_jerk_psd_m2_s5: power spectral density of the body's white jerk (process noise).
        wheel_jerk_psd_m2_s5: the same for the wheel.
        maximum_abs_height_m: a height further from rest than this is rejected.
        maximum_innovation_m: once settled, a height further than this from the prediction is
            rejected (at slow rates the acceleration bound below may be larger, and decides).
        maximum_acceleration_m_s2: the largest acceleration a real motion has; the innovation
            bound is at least this times the sample period squared (module docstring).
        maximum_gap_s: after a gap without accepted samples longer than this, an axis restarts.
        minimum_dt_s: a sample period below this (or not finite) rejects the sample.
        settling_time_s: time after a (re)start before the estimate is reported as settled.
    """

    height_resolution_m: float = 1e-4
    height_noise_m: float = 0.0
    body_jerk_psd_m2_s5: float = 1.0
    wheel_jerk_psd_m2_s5: float = 100.0
    maximum_abs_height_m: float = 1.0
    maximum_innovation_m: float = 0.02
    maximum_acceleration_m_s2: float = 200.0
    maximum_gap_s: float = 0.05
    minimum_dt_s: float = 1e-4
    settling_time_s: float = 0.1

    def __post_init__(self) -> None:
        if not self.measurement_variance_m2 > 0.0:
            raise ValueError("the height resolution or the height noise must be positive")
        if self.body_jerk_psd_m2_s5 <= 0.0 or self.wheel_jerk_psd_m2_s5 <= 0.0:
            raise ValueError("the jerk power spectral densities must be positive")
        if not 0.0 < self.minimum_dt_s < self.maximum_gap_s:
            raise ValueError("the sample period limits need 0 < minimum_dt_s < maximum_gap_s")

    @property
    def measurement_variance_m2(self) -> float:
        """Variance of one height sample's error in m^2 (quantisation plus noise)."""
        return self.height_resolution_m**2 / 12.0 + self.height_noise_m**2

    @classmethod
    def from_table(
        cls, values: dict, prefix: str = "estimator.", source: str | None = None
    ) -> VelocityEstimatorSettings:
        """Build from a TOML table; unknown fields and out-of-range values are ConfigErrors."""
        bounds: dict[str, tuple[float | None, float | None]] = {
            "height_resolution_m": (0.0, 0.01),
            "height_noise_m": (0.0, 0.01),
            "body_jerk_psd_m2_s5": (1e-6, 1e8),
            "wheel_jerk_psd_m2_s5": (1e-6, 1e8),
            "maximum_abs_height_m": (1e-3, 10.0),
            "maximum_innovation_m": (1e-4, 10.0),
            "maximum_acceleration_m_s2": (0.0, 1e5),
            "maximum_gap_s": (1e-3, 10.0),
            "minimum_dt_s": (1e-6, 1e-3),
            "settling_time_s": (0.0, 10.0),
        }
        try:
            return replace_numbers(cls(), values, prefix, source, bounds)
        except ConfigError:
            raise
        except ValueError as error:  # a combination rejected by __post_init__
            raise ConfigError(prefix.rstrip("."), dict(values), str(error), source) from None


def steady_state_gain(
    dt_s: float, jerk_psd_m2_s5: float, measurement_variance_m2: float
) -> tuple[float, float, float]:
    """Steady-state Kalman gain of the constant-acceleration model for one sample period.

    Returns the gains (height 1, velocity 1/s, acceleration 1/s^2) that multiply the innovation
    (measured minus predicted height, m). The Riccati equation is solved in the scaled state
    (height, velocity dt, acceleration dt^2) where only the tracking index q dt^5 / r matters;
    it is clipped to [1e-30, 1e20], inside which the solver is accurate (outside, the filter
    would be a pure hold or a pure follower anyway). All arguments must be positive.
    """
    tracking_index = min(max(jerk_psd_m2_s5 * dt_s**5 / measurement_variance_m2, 1e-30), 1e20)
    transition = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    process = tracking_index * np.array(
        [[1.0 / 20.0, 1.0 / 8.0, 1.0 / 6.0], [1.0 / 8.0, 1.0 / 3.0, 0.5], [1.0 / 6.0, 0.5, 1.0]]
    )
    observation = np.array([[1.0], [0.0], [0.0]])
    prior = solve_discrete_are(transition.T, observation, process, np.array([[1.0]]))
    scaled = prior[:, 0] / (prior[0, 0] + 1.0)
    return float(scaled[0]), float(scaled[1]) / dt_s, float(scaled[2]) / dt_s**2


class _AxisFilter:
    """The filter of one height: state, gain cache and the accept/hold/restart logic."""

    def __init__(self, jerk_psd_m2_s5: float, settings: VelocityEstimatorSettings) -> None:
        self._jerk_psd_m2_s5 = jerk_psd_m2_s5
        self._settings = settings
        self._gains: dict[int, tuple[float, float, float]] = {}
        self._last_gain_dt_s = math.nan
        self._last_gain = (0.0, 0.0, 0.0)
        """The gain of the latest sample period (s) looked up: no cache key per period."""
        self.reset()

    def reset(self) -> None:
        self.height_m = 0.0
        self.velocity_m_s = 0.0
        self.acceleration_m_s2 = 0.0
        self.initialised = False
        self.gap_s = 0.0
        self.time_since_start_s = 0.0
        self.starts = 0
        self.reacquisitions = 0
        self._accepted_m = 0.0
        """The latest accepted sample (m)."""
        self._rejected_m: float | None = None
        """The latest sample, if it was rejected against the prediction one period after the
        latest accepted one (m)."""
        self._rejected_dt_s = 0.0
        """That period (s): the confirmation must come one equal period later."""

    def gain(self, dt_s: float) -> tuple[float, float, float]:
        if dt_s == self._last_gain_dt_s:  # every period of a fixed-rate loop
            return self._last_gain
        key = round(dt_s * 1e6)
        gain = self._gains.get(key)
        if gain is None:
            if len(self._gains) >= GAIN_CACHE_SIZE:
                del self._gains[next(iter(self._gains))]
            gain = steady_state_gain(
                dt_s, self._jerk_psd_m2_s5, self._settings.measurement_variance_m2
            )
            self._gains[key] = gain
        self._last_gain_dt_s, self._last_gain = dt_s, gain
        return gain

    def update(self, measured_m: float, dt_s: float) -> bool:
        """Advance by ``dt_s`` with ``measured_m``; return whether the sample was accepted."""
        settings = self._settings
        if not (math.isfinite(measured_m) and abs(measured_m) <= settings.maximum_abs_height_m):
            self.gap_s += dt_s
            self._rejected_m = None  # a confirmation must be the very next sample
            return False
        elapsed_s = self.gap_s + dt_s
        if not self.initialised or elapsed_s > settings.maximum_gap_s:
            self._start(measured_m)
            return True
        predicted_m = self.height_m + elapsed_s * (
            self.velocity_m_s + 0.5 * elapsed_s * self.acceleration_m_s2
        )
        predicted_velocity_m_s = self.velocity_m_s + elapsed_s * self.acceleration_m_s2
        innovation_m = measured_m - predicted_m
        settled = self.time_since_start_s >= settings.settling_time_s
        bound_m = max(settings.maximum_innovation_m,  # the second one only at slow rates
                      settings.maximum_acceleration_m_s2 * dt_s * dt_s)
        if settled and abs(innovation_m) > bound_m:
            rejected_m = self._rejected_m
            if (rejected_m is not None and dt_s == self._rejected_dt_s
                    and abs(measured_m - 2.0 * rejected_m + self._accepted_m) <= bound_m):
                self._reacquire(measured_m, rejected_m, dt_s)
                return True
            self._rejected_m = measured_m if self.gap_s == 0.0 else None
            self._rejected_dt_s = dt_s
            self.gap_s = elapsed_s
            return False
        self._rejected_m = None
        self._accepted_m = measured_m
        gain_height, gain_velocity_1_s, gain_acceleration_1_s2 = self.gain(elapsed_s)
        height_m = predicted_m + gain_height * innovation_m
        velocity_m_s = predicted_velocity_m_s + gain_velocity_1_s * innovation_m
        acceleration_m_s2 = self.acceleration_m_s2 + gain_acceleration_1_s2 * innovation_m
        if not math.isfinite(height_m + velocity_m_s + acceleration_m_s2):
            self._start(measured_m)  # defensive: cannot happen with bounded inputs and gap
            return True
        self.height_m = height_m
        self.velocity_m_s = velocity_m_s
        self.acceleration_m_s2 = acceleration_m_s2
        self.gap_s = 0.0
        self.time_since_start_s += elapsed_s
        return True

    def _reacquire(self, measured_m: float, rejected_m: float, dt_s: float) -> None:
        """Continue from the last accepted, the rejected and this sample, one period ``dt_s``
        apart each (m, m, s)."""
        self.height_m = measured_m
        self.velocity_m_s = (measured_m - rejected_m) / dt_s
        self.acceleration_m_s2 = (measured_m - 2.0 * rejected_m + self._accepted_m) / (dt_s * dt_s)
        self.time_since_start_s += self.gap_s + dt_s
        self.gap_s = 0.0
        self._rejected_m = None
        self._accepted_m = measured_m
        self.reacquisitions += 1

    def _start(self, measured_m: float) -> None:
        self._rejected_m = None
        self._accepted_m = measured_m
        self.height_m = measured_m
        self.velocity_m_s = 0.0
        self.acceleration_m_s2 = 0.0
        self.initialised = True
        self.gap_s = 0.0
        self.time_since_start_s = 0.0
        self.starts += 1


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True, slots=True)
class VelocityEstimate:
    """One estimator output, all SI; always finite.

    Attributes:
        body_velocity_m_s: estimated z_s' (x2).
        wheel_velocity_m_s: estimated z_u' (x4).
        body_height_m: filtered z_s.
        wheel_height_m: filtered z_u.
        body_acceleration_m_s2: estimated z_s''.
        wheel_acceleration_m_s2: estimated z_u''.
        body_sample_accepted: this period's body height updated the estimate.
        wheel_sample_accepted: this period's wheel height updated the estimate.
        settled: both axes have run on accepted samples for ``settling_time_s`` since their
            last (re)start; before that the velocities are not to be trusted.
    """

    body_velocity_m_s: float
    wheel_velocity_m_s: float
    body_height_m: float
    wheel_height_m: float
    body_acceleration_m_s2: float
    wheel_acceleration_m_s2: float
    body_sample_accepted: bool
    wheel_sample_accepted: bool
    settled: bool


class VelocityEstimator:
    """Body and wheel velocity from the two measured heights (see the module docstring)."""

    def __init__(self, settings: VelocityEstimatorSettings | None = None) -> None:
        self.settings = settings if settings is not None else VelocityEstimatorSettings()
        self._body = _AxisFilter(self.settings.body_jerk_psd_m2_s5, self.settings)
        self._wheel = _AxisFilter(self.settings.wheel_jerk_psd_m2_s5, self.settings)
        self.rejected_body_samples = 0
        self.rejected_wheel_samples = 0

    def reset(self) -> None:
        """Forget the state (the next valid samples restart both axes); counters restart too."""
        self._body.reset()
        self._wheel.reset()
        self.rejected_body_samples = 0
        self.rejected_wheel_samples = 0

    @property
    def initialised(self) -> bool:
        """Both axes have started on an accepted sample since the last reset."""
        return self._body.initialised and self._wheel.initialised

    @property
    def starts(self) -> int:
        """How many times an axis (re)started since the last reset (both axes counted)."""
        return self._body.starts + self._wheel.starts

    @property
    def reacquisitions(self) -> int:
        """How many times an axis re-acquired on a confirmed fast motion (both axes)."""
        return self._body.reacquisitions + self._wheel.reacquisitions

    @property
    def settled(self) -> bool:
        """Both axes have run on accepted samples for ``settling_time_s`` since their last
        (re)start."""
        settling_s = self.settings.settling_time_s
        body, wheel = self._body, self._wheel
        return (body.initialised and wheel.initialised
                and body.time_since_start_s >= settling_s
                and wheel.time_since_start_s >= settling_s)

    def update(self, body_height_m: float, wheel_height_m: float, dt_s: float) -> VelocityEstimate:
        """Take one sample of both heights (m), ``dt_s`` seconds after the previous one."""
        return self.estimate(*self.step(body_height_m, wheel_height_m, dt_s))

    def step(self, body_height_m: float, wheel_height_m: float, dt_s: float
             ) -> tuple[bool, bool]:
        """:meth:`update` without building its estimate (a caller that needs only the
        flags, once per period): whether the body and the wheel height were accepted."""
        if math.isfinite(dt_s) and dt_s >= self.settings.minimum_dt_s:
            body_accepted = self._body.update(body_height_m, dt_s)
            wheel_accepted = self._wheel.update(wheel_height_m, dt_s)
        else:
            body_accepted = wheel_accepted = False
        self.rejected_body_samples += not body_accepted
        self.rejected_wheel_samples += not wheel_accepted
        return body_accepted, wheel_accepted

    def estimate(self, body_accepted: bool, wheel_accepted: bool) -> VelocityEstimate:
        """The estimate as of the latest sample, with its acceptance flags."""
        body, wheel = self._body, self._wheel
        return VelocityEstimate(
            body.velocity_m_s, wheel.velocity_m_s, body.height_m, wheel.height_m,
            body.acceleration_m_s2, wheel.acceleration_m_s2, body_accepted, wheel_accepted,
            self.settled,
        )
