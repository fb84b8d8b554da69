"""The bellow's static gauge pressure: the reference the controllers' pressure deviation is taken
from, estimated because the load is not measured.

The controllers keep their design model (the paper's): its bellow pressure P_as is the
deviation from the static pressure, the one that holds the body at rest at the design ride
height. The sensor on the wire reads the GAUGE pressure P_g = P - P_atm. So the daemon's
measurement path (and the offline one that reproduces it) gives the controllers

    P_as = P_g - P_static_hat

with a static-pressure reference chosen by :class:`StaticPressureSettings` ``mode``:

* ``zero``: P_static_hat = 0 and the reading is passed on unchanged, bit for bit. The paper
  plant is a deviation model without gravity: its gauge pressure on the wire *is* P_as.
* ``estimated``: a physical corner, whose static pressure P_static = (m_s g - F_0) / A depends
  on the load m_s, which nobody measures. It is estimated from the corner's force balance.

Design of the estimate
----------------------
On the body (d = z_s - z_u the deflection from ride height, F_0 the coil spring's force at ride
height, k_s its rate, c_a the damper, F_e(d) the bump stops, A the bellow's effective area)::

    m_s (g + z_s'') = A P_g + F_0 - k_s d - c_a d' + F_e(d)  =: F

At rest this is the static force balance m_s g = A P_static + F_0 - k_s d. Moving, the body's
inertia m_s z_s'' and the damper's c_a d' are large (on a bump, tens of kPa worth of pressure),
but both are derivatives of measured heights. So the force without the damper, the deflection
and the body height each pass the same low-pass H (three cascaded first-order lags of
``time_constant_s`` tau, each the exact zero-order-hold update x += (1 - exp(-dt/tau)) (u - x)),
and the derivatives are central differences of the *filtered* signals, where they are smooth::

    F_f = H[A P_g + F_0 - k_s d + F_e(d)],  d_f = H[d],  z_f = H[z_s]
    m_hat = (F_f[k-1] - c_a (d_f[k] - d_f[k-2]) / (2 dt))
            / (g + (z_f[k] - 2 z_f[k-1] + z_f[k-2]) / dt^2)
    P_static_hat = (m_hat g - F_0) / A

(one sample late, so the differences are centred). H is linear and time invariant, so it
commutes with the differences: for a constant load the filtered force balance is exact, F_f =
m_s (g + H[z_s'']), and the road drops out. What is left: sensor noise (amplified by the second
difference of the acceleration term: hence a low-pass of third order), the sensor lags (heights
and pressure lag differently), the O(dt^2) of the differences and any mismatch of the corner
data (A, k_s, F_0, c_a, the stops). A changing load is seen through H: after a step the error
stays within 10 % in about 5 tau. The force includes the stops' F_e(d) with the corner's stop
gaps and rates, so resting on a stop (a load step the valve has not caught up with, a drained
bellow) keeps the balance right. Two designs that were dropped: a two-stage low-pass of P_g -
k_s d / A alone (no inertia term) needed tau = 0.5 s against the road and then seconds after a
load step, and holding the estimate while on a stop left sky-hook and LQR resting on the stop
after a 550 -> 700 kg step (the reference stayed at the old load, so the pressure looked right).
The derivatives taken as tau s H (stage differences) instead of central differences were 2 % off
at 500 Hz, 6 kPa of error while the body oscillated.

Measured (``benchmarks/static_pressure.py --fast-time-constant 0``, the slow balance alone:
physical corner under LQR at 500 Hz, true heights
and velocities, the pressure deviation from this estimate fed with the corner's sensor readings,
0.1 mm and 500 Pa of noise, 100 and 200 Hz lags), RMS error of the deviation against the true one
after 0.5 s, in kPa, for tau = 0.025 / 0.05 / 0.1 s: ISO B at 20 m/s 2.4 / 0.67 / 0.52, ISO D at
30 m/s 2.8 / 1.0 / 0.69, bumps 5 cm x 5 m at 10 m/s and 8 cm x 2 m at 20 m/s 2.3 / 0.7 / 0.55;
Wk RMS within 0.7 % of the true-deviation run there. A 550 -> 700 kg step (3.1 bar) settles to
10 % of the step in 0.14 / 0.27 / 0.53 s and to 1 % in - / 0.43 / 0.87 s (at 0.025 s the noise
exceeds 1 %); LQR's Wk grows from 0.166 to 0.179 / 0.221 / 0.340 m/s^2 meanwhile. Hence the
default tau = 0.05 s. The paper's load m_s = 550 + 100 sin(pi t) (2.1 bar at 0.5 Hz) is a load no
static estimate follows: 34 / 67 / 123 kPa RMS, and LQR's Wk 0.23 / 0.55 / 0.91 against 0.17.

A changing load
---------------
The low-pass lags a load that changes by about 3 tau (0.15 s): a load swinging at 0.5 Hz (the
paper's, or a load transfer in a slalom) is followed 0.5 rad late, and the controllers then
act on the error. A shorter tau follows it but lets more of the height noise through the
second difference (its RMS grows about as tau^-2.5), which costs comfort on constant loads. So
a second balance with a shorter ``fast_time_constant_s`` (default 0.03 s) runs beside the slow
one on the same samples, and the estimate is the slow one plus the fast one's departure from
it beyond ``fast_dead_band_pa`` (default 10 kPa, continuous in the departure). On a constant
load the departure is the fast filter's noise (the physical corner with its 0.1 mm height
noise, at rest, over a 2 cm bump and on ISO B: 1.3 kPa RMS, at most 5.4 kPa in 4 s), so inside
the band the estimate is the slow one bit for bit; a load that changes by more than the band
within the lag is followed with the fast filter's lag. Both balances are exact for a constant
load, so the estimate is too. On a stop, and for 10 fast time constants after, the fast share
may shrink but not grow (the stops' model is the least exact part of the balance: on the
physical corner's 12 cm x 3 m bump at 8 m/s, passive through the sensor path, following the
fast balance there took the estimator's body-velocity error from 1.4 to 10.4 %).
Measured through the offline sensor path (500 Hz, proposed_road,
LQR, sky-hook; 170 roads of five physical suites: the built-in one, the random, robustness and
long-wave suites and 40 more random roads, seed 2026), Wk change against passive, mean, slow
balance alone -> with the fast one: LQR -20.4 -> -21.4 %, proposed_road -23.0 -> -23.2 %,
sky-hook -18.7 -> -18.9 %; 397 of the 510 runs unchanged bit for bit, the valve's total
variation +2 % on average (at most 1.55 times); the largest gains on swinging loads (LQR on
the physical paper scenario -31.9 -> -47.7 %, a 542 +- 79 kg load at 0.56 Hz +35.2 ->
-13.1 %), the largest loss on a 40 kg load step on a flat road (proposed_road -8.6 -> +1.9 %
against a passive Wk of 0.068 m/s^2). Measured beside it: tau alone at 0.03 / 0.02 s (LQR
-22.0 / -22.5 %, but proposed_road's long waves -35.1 -> -33.4 / -31.7 % and at 0.02 s the
2 cm x 10 m bump at 5 m/s +47 points), a fast balance at 0.02 s with a 5 or 15 kPa band (LQR -22.5
/ -21.8 %, but 1.35 / 1.13 times the valve work on average, up to 4 times), a four-stage filter
with a lead (x4 + 3 (x3 - x4): a quarter of the lag, LQR -22.5 %, the long waves -33.6 %);
these without the hold on the stops.

* **Start.** The first sample initialises every stage on itself, i.e. assumes the corner at
  rest: m_hat g = A P_g + F_0 - k_s d + F_e(d). A corner that starts moving (the paper
  scenario's x1(0) = 5 cm, +0.5 bar) starts with that error, which decays with the filter.
  A sample repeated unchanged (an emulator's pre-roll sends the t = 0 frame until the daemon
  engages) leaves every stage exactly where it is, so a lock-step run equals the offline run.
  The estimate is not reset when the controller engages: the load does not change then.
* **Guards.** A sample that is not finite does not update the filter (the deviation uses the
  held estimate); the denominator is kept at or above g / 10 (a body falling freely for
  several tau, which no corner does).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pneusus_hil.config import choice, reject_unknown_keys, replace_numbers, table
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.bump_stops import (
    BUMP_STOP_BOUNDS,
    BUMP_STOP_FIELDS,
    bump_stop_force_n,
)

STATIC_PRESSURE_MODES: tuple[str, ...] = ("zero", "estimated")

_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "bellow_area_m2": (1e-5, 1.0),
    "spring_force_at_ride_height_n": (0.0, 1e6),
    "suspension_stiffness_n_m": (0.0, 1e7),
    "suspension_damping_n_s_m": (0.0, 1e6),
    **BUMP_STOP_BOUNDS,
    "gravity_m_s2": (0.1, 100.0),
    "time_constant_s": (0.001, 100.0),
    "fast_time_constant_s": (0.0, 100.0),
    "fast_dead_band_pa": (0.0, 1e7),
}
_MINIMUM_GRAVITY_SHARE = 0.1
ZERO_MODE_IMPLAUSIBLE_PA = 150e3
"""A gauge reading above this (Pa) on every one of the first :data:`ZERO_MODE_CHECK_SAMPLES`
samples in ``zero`` mode is a physical corner's static pressure, not the paper corner's
deviation (whose static pressure is 0 and whose shipped starts are within +-50 kPa): the
estimator then says so in :attr:`StaticPressureEstimator.zero_mode_warning`. A physical corner
lighter than about 480 kg (static gauge pressure below 1.5 bar) is not recognised."""
ZERO_MODE_CHECK_SAMPLES = 10
_STAGES = 3
_HOLD_AFTER_STOP_TIME_CONSTANTS = 10.0
"""The fast balance's share is held while on a stop and for this many of its time constants
after (its stages carry the stops' model error that long)."""


@dataclass(frozen=True)
class StaticPressureSettings:
    """How the daemon gets the static gauge pressure it subtracts (SI). The corner data default
    to the physical corner's (:class:`plant_emulator.physical_parameters.PhysicalParameters`,
    same field names); ``mode`` defaults to ``zero``, the paper corner.

    Attributes:
        mode: ``zero`` (the paper corner) or ``estimated`` (a physical corner).
        bellow_area_m2: A, the bellow's effective area at ride height.
        spring_force_at_ride_height_n: F_0 of the coil spring at the design ride height.
        suspension_stiffness_n_m: k_s of the coil spring in parallel with the bellow.
        suspension_damping_n_s_m: c_a of the damper.
        compression_stop_gap_m: free compression from ride height before the jounce stop.
        rebound_stop_gap_m: free extension from ride height before the rebound stop.
        bump_stop_stiffness_n_m: k of both stops, F = k e + k3 e^3 for penetration e.
        bump_stop_cubic_stiffness_n_m3: k3 of both stops.
        gravity_m_s2: g.
        time_constant_s: tau of each of the three lag stages.
        fast_time_constant_s: tau of a second, faster force balance for a load that changes
            (0: none, the estimate is the slow one alone); see "A changing load" in the module
            docstring.
        fast_dead_band_pa: how far, in Pa of static pressure, the fast estimate may depart
            from the slow one before the estimate follows it (by the excess).
    """

    mode: str = "zero"
    bellow_area_m2: float = 0.0047
    spring_force_at_ride_height_n: float = 4000.0
    suspension_stiffness_n_m: float = 16000.0
    suspension_damping_n_s_m: float = 2300.0
    compression_stop_gap_m: float = 0.04
    rebound_stop_gap_m: float = 0.04
    bump_stop_stiffness_n_m: float = 50_000.0
    bump_stop_cubic_stiffness_n_m3: float = 2e9
    gravity_m_s2: float = 9.80665
    time_constant_s: float = 0.05
    fast_time_constant_s: float = 0.03
    fast_dead_band_pa: float = 10_000.0

    def __post_init__(self) -> None:
        if self.mode not in STATIC_PRESSURE_MODES:
            raise ValueError(f"mode must be one of {', '.join(STATIC_PRESSURE_MODES)}, "
                             f"not {self.mode!r}")
        for name in ("bellow_area_m2", "gravity_m_s2", "time_constant_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive")
        for name in ("fast_time_constant_s", "fast_dead_band_pa"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"{name} must be finite and not negative")

    def bump_stops(self) -> dict[str, float]:
        """The corner's bump stops for the model-based filter (the fields of the same names
        of ``[estimator]``): this corner data in ``estimated`` mode (a physical corner), none
        (an empty table) in ``zero`` mode (the paper corner has no stops)."""
        if self.mode != "estimated":
            return {}
        return {name: getattr(self, name) for name in BUMP_STOP_FIELDS}

    @classmethod
    def from_table(cls, values: Mapping[str, Any], prefix: str = "static_pressure.",
                   source: str | None = None) -> StaticPressureSettings:
        """The daemon's ``[static_pressure]`` table; unknown fields and out-of-range values
        are ConfigErrors naming the field."""
        values = dict(table(values, prefix.rstrip("."), source))
        reject_unknown_keys(values, ("mode", *_BOUNDS), prefix, source)
        mode = choice(values.pop("mode", "zero"), f"{prefix}mode", STATIC_PRESSURE_MODES,
                      source)
        try:
            return replace_numbers(cls(mode=mode), values, prefix, source, _BOUNDS)
        except ConfigError:
            raise
        except ValueError as error:  # a value rejected by __post_init__
            raise ConfigError(prefix.rstrip("."), dict(values), str(error), source) from None


class _ForceBalance:
    """One force-balance filter of the module docstring at one time constant: the low-pass H
    of the force, deflection and height and the load they balance. Pure; the caller checks
    that the samples are finite."""

    def __init__(self, settings: StaticPressureSettings, time_constant_s: float) -> None:
        self.settings = settings
        self.time_constant_s = time_constant_s
        self._gain_dt_s = math.nan
        self._gain = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next sample initialises every stage on itself."""
        self.started = False
        self._force = [0.0] * _STAGES
        self._deflection = [0.0] * _STAGES
        self._height = [0.0] * _STAGES
        self._history = [0.0] * 5
        self.mass_kg = math.nan
        """The load that balances the filtered forces, m_hat in kg."""

    def update(self, force_n: float, deflection_m: float, height_m: float, dt_s: float) -> None:
        """One more sample, ``dt_s`` s (positive, finite) after the previous one; the first
        sample initialises every stage on itself (the corner taken to be at rest)."""
        if not self.started:
            self._force = [force_n] * _STAGES
            self._deflection = [deflection_m] * _STAGES
            self._height = [height_m] * _STAGES
            self._history = [force_n, deflection_m, deflection_m, height_m, height_m]
            self.started = True
            self._combine(dt_s)
            return
        if dt_s != self._gain_dt_s:
            self._gain = -math.expm1(-dt_s / self.time_constant_s)
            self._gain_dt_s = dt_s
        gain = self._gain
        force, deflection, height = self._force, self._deflection, self._height
        # the filtered force, deflection and height of the previous sample, and the
        # deflection and height of the one before (for the central differences)
        self._history = [force[2], deflection[2], self._history[1], height[2],
                         self._history[3]]
        for stages, sample in ((force, force_n), (deflection, deflection_m),
                               (height, height_m)):
            stages[0] += gain * (sample - stages[0])
            stages[1] += gain * (stages[0] - stages[1])
            stages[2] += gain * (stages[1] - stages[2])
        self._combine(dt_s)

    def _combine(self, dt_s: float) -> None:
        """The force balance of the previous sample: its filtered force against the central
        differences of the filtered deflection and height around it."""
        s = self.settings
        force_n, _, deflection_before_m, height_m, height_before_m = self._history
        deflection_rate_m_s = (self._deflection[2] - deflection_before_m) / (2.0 * dt_s)
        acceleration_m_s2 = (self._height[2] - 2.0 * height_m + height_before_m) / (dt_s * dt_s)
        gravity = s.gravity_m_s2
        self.mass_kg = (force_n - s.suspension_damping_n_s_m * deflection_rate_m_s) / max(
            gravity + acceleration_m_s2, _MINIMUM_GRAVITY_SHARE * gravity)


class StaticPressureEstimator:
    """The static-pressure reference of :class:`StaticPressureSettings` (see the module
    docstring); pure: no clock, the samples and their period are passed in."""

    def __init__(self, settings: StaticPressureSettings | None = None) -> None:
        self.settings = settings or StaticPressureSettings()
        self.estimating = self.settings.mode == "estimated"
        self.zero_mode_warning = ""
        """In ``zero`` mode, a one-line warning once the first samples show a physical
        corner's static pressure (:data:`ZERO_MODE_IMPLAUSIBLE_PA`); "" otherwise. The
        readings still pass unchanged: a warning, not a fault."""
        self._zero_mode_checked = 0
        self._zero_mode_lowest_pa = math.inf
        self._slow = _ForceBalance(self.settings, self.settings.time_constant_s)
        self._fast = (_ForceBalance(self.settings, self.settings.fast_time_constant_s)
                      if self.settings.fast_time_constant_s > 0.0 else None)
        self._dead_band_kg = (self.settings.fast_dead_band_pa * self.settings.bellow_area_m2
                              / self.settings.gravity_m_s2)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next sample initialises the filter."""
        self._slow.reset()
        if self._fast is not None:
            self._fast.reset()
        self.static_pressure_pa = 0.0
        """The current static gauge pressure estimate P_static_hat in Pa (0 in ``zero``)."""
        self.mass_kg = math.nan
        """The load the estimate stands for, m_hat in kg (NaN in ``zero`` or before a
        sample)."""
        self.deviation_pa = 0.0
        """The controllers' pressure of the latest sample, P_g - P_static_hat, in Pa."""
        self.held_samples = 0
        """Samples that did not update the estimate (not finite)."""
        self._excess_kg = 0.0
        self._hold_samples = 0

    @property
    def zero_mode_judging(self) -> bool:
        """True while ``zero`` mode has judged fewer than :data:`ZERO_MODE_CHECK_SAMPLES`
        finite samples: until then :attr:`zero_mode_warning` may still appear."""
        return not self.estimating and self._zero_mode_checked < ZERO_MODE_CHECK_SAMPLES

    def _check_zero_mode(self, gauge_pressure_pa: float) -> None:
        """One of the first samples in ``zero`` mode (finite ones only)."""
        if not math.isfinite(gauge_pressure_pa):
            return
        self._zero_mode_checked += 1
        self._zero_mode_lowest_pa = min(self._zero_mode_lowest_pa, gauge_pressure_pa)
        if (self._zero_mode_checked == ZERO_MODE_CHECK_SAMPLES
                and self._zero_mode_lowest_pa > ZERO_MODE_IMPLAUSIBLE_PA):
            self.zero_mode_warning = (
                f"static_pressure.mode is \"zero\" (the paper corner, whose gauge pressure is "
                f"the deviation) but the bellow read at least "
                f"{self._zero_mode_lowest_pa / 1e3:.0f} kPa on each of the first "
                f"{ZERO_MODE_CHECK_SAMPLES} sensor frames: a real corner's static pressure. "
                f"The controllers take it for an error and vent; set static_pressure.mode = "
                f"\"estimated\" and the corner's data (README, Deployment)")

    def update(self, gauge_pressure_pa: float, body_height_m: float, wheel_height_m: float,
               dt_s: float) -> float:
        """Take one sample (gauge pressure Pa, body and wheel height m, ``dt_s`` s after the
        previous one) and return the controllers' pressure P_g - P_static_hat in Pa. In
        ``zero`` mode that is ``gauge_pressure_pa`` itself."""
        if not self.estimating:
            if self._zero_mode_checked < ZERO_MODE_CHECK_SAMPLES:
                self._check_zero_mode(gauge_pressure_pa)
            self.deviation_pa = gauge_pressure_pa
            return gauge_pressure_pa
        deflection_m = body_height_m - wheel_height_m
        usable = math.isfinite(gauge_pressure_pa) and math.isfinite(deflection_m)
        if usable and (not self._slow.started or (math.isfinite(dt_s) and dt_s > 0.0)):
            s = self.settings
            stop_force_n = bump_stop_force_n(
                deflection_m, s.compression_stop_gap_m, s.rebound_stop_gap_m,
                s.bump_stop_stiffness_n_m, s.bump_stop_cubic_stiffness_n_m3)
            force_n = (s.bellow_area_m2 * gauge_pressure_pa + s.spring_force_at_ride_height_n
                       - s.suspension_stiffness_n_m * deflection_m + stop_force_n)
            self._update_estimate(force_n, deflection_m, body_height_m, dt_s,
                                  on_stop=stop_force_n != 0.0)
        else:
            self.held_samples += 1
        self.deviation_pa = gauge_pressure_pa - self.static_pressure_pa
        return self.deviation_pa

    def _update_estimate(self, force_n: float, deflection_m: float, height_m: float,
                         dt_s: float, on_stop: bool) -> None:
        """Update the slow balance (and the fast one) with the suspension force on the body
        without the damper, A P_g + F_0 - k_s d + F_e(d), and form the estimate."""
        s = self.settings
        self._slow.update(force_n, deflection_m, height_m, dt_s)
        mass_kg = self._slow.mass_kg
        if self._fast is not None:
            self._fast.update(force_n, deflection_m, height_m, dt_s)
            departure_kg = self._fast.mass_kg - mass_kg
            band_kg = self._dead_band_kg
            excess_kg = (math.copysign(abs(departure_kg) - band_kg, departure_kg)
                         if abs(departure_kg) > band_kg else 0.0)  # 0.0 for NaN
            if on_stop:  # the stops' model is the least exact part of the balance
                self._hold_samples = (math.ceil(_HOLD_AFTER_STOP_TIME_CONSTANTS
                                                * s.fast_time_constant_s / dt_s)
                                      if math.isfinite(dt_s) and dt_s > 0.0 else 1)
            elif self._hold_samples > 0:
                self._hold_samples -= 1
            if self._hold_samples > 0:  # no more than before the stop, and no more than now
                held_kg = self._excess_kg
                excess_kg = (min(held_kg, max(excess_kg, 0.0)) if held_kg >= 0.0
                             else max(held_kg, min(excess_kg, 0.0)))
            self._excess_kg = excess_kg
            mass_kg += excess_kg
        self.mass_kg = mass_kg
        self.static_pressure_pa = (
            mass_kg * s.gravity_m_s2 - s.spring_force_at_ride_height_n) / s.bellow_area_m2
