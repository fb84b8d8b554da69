"""Body and wheel state from both heights and the bellow pressure: a model-based Kalman filter.

Why a model and why this structure
----------------------------------
The command-filtered controllers (CFC, proposed) differentiate their virtual controls twice, so
what they do with an estimate depends on the *second derivative of the height* and the *first
derivative of the velocity* they are given: a 10 um quantisation step must not reach them as a
step. A kinematic filter (:mod:`pneusus_hil.estimation.velocity`) or any Kalman filter that
corrects the heights with the raw innovation passes a share K of every quantisation step
straight into the estimate (K about 0.1 to 0.5 at useful bandwidths), and the valve command
chatters. This filter keeps the estimate smooth and still without lag by

1. **knowing the force that moves the body**: the measured bellow pressure enters the nominal
   linear quarter-car model as the input A_as P, so the estimate follows the fast transients
   (valve at its limit, initial release) by prediction, not by correction;
2. **correcting through low-passed heights**: each measured height passes through
   ``filter_order`` cascaded first-order lags (bandwidths ``body_filter_bandwidth_rad_s`` and
   ``wheel_filter_bandwidth_rad_s``); the model is augmented with the same lags and the
   steady-state Kalman gain is designed for the *filtered* heights, each with the (design)
   variance ``*_filtered_height_variance_m2``. The corrections then roll off with the filter
   order above its bandwidth instead of passing white quantisation noise through; the filter's
   delay is part of the model, so it is compensated, not added;
3. **acquiring fast after a (re)start**: for ``acquisition_time_s`` the raw heights are used as
   well, with the quantisation variance growing linearly in 1/w to infinity; the gains of this
   phase come from the Riccati recursion started at the steady-state covariance plus the
   initial uncertainty of the body disturbance and of the road velocity and acceleration (the
   paper's plant starts at rest on a moving road, 0.27 m/s^2 of unknown k_a force);
4. **identifying the pneumatic stiffness**: k_a (unknown to the controllers, about 19 % of k_s)
   is the largest model error in steady state. A scalar recursive least-squares estimate with
   forgetting time ``stiffness_forgetting_time_s`` regresses the body disturbance estimate on
   -(z_s - z_u)/m_s and feeds k_a (z_s - z_u) back as a known force (body -, wheel +);
5. **conditioning the body height**: the height given to the controller is
   h' = v + a (z_s - h), the integral of the estimated velocity pulled towards the estimated
   height at ``height_blend_bandwidth_rad_s``, so its second difference is the velocity's first
   difference (half the noise of the filter's own height in closed loop, measured);
6. **identifying the sprung mass** (``mass``, :mod:`pneusus_hil.estimation.mass`): a least
   squares fit of (m, k_a) on the band-passed force balance of the measured heights and
   pressure, separate from this filter (so its lags and d do not enter the fit). The model keeps
   the nominal mass and carries a_m = (m_nom / m_hat - 1) F_b / m_nom as a known body
   acceleration, F_b its own force on the body, low-passed so a new fit never arrives as a
   step. With the nominal mass in the model a 400 kg car gave a body-velocity error of 38 %
   on class B at 20 m/s (proposed_road, 500 Hz, sensor path) and -1 % against passive where
   full state gives -32 %; identified: 24 % and -17 %.

Model (SI, nominal values of the controllers' :class:`NominalModel` plus the tire of Table 2)::

    z_s'' = (A P + F_x - k_s (z_s - z_u) - c_a (z_s' - z_u') - F_k) / m_s + a_m + d
    z_u'' = (k_s (z_s - z_u) + c_a (z_s' - z_u') - A P - F_x + F_k - k_t (z_u - z_r)
             - c_t (z_u' - z_r')) / m_u
    d'   = w_d            (body disturbance: mass ratio, k_a residual, p(t) has no effect)
    z_r  = y + rho        (road: a smooth part and an ISO 8608 rough part)
    y''' = w_j            (smooth road: constant acceleration between white jerks)
    rho'' = -w_l w_h rho - (w_l + w_h) rho' + w_h w_r     (rough road, below)
    F_x' = w_f            (bellow force beyond a saturated pressure sensor, below)

with F_k = k_a_hat (z_s - z_u). States (z_s, z_s', z_u, z_u', d, y, y', y'', rho, rho', F_x),
white noises of power spectral densities ``body_disturbance_rate_psd_m2_s5``,
``road_jerk_psd_m2_s5``, the road intensity q of the level the filter runs at, and
``saturated_force_rate_psd_n2_s``. Discretised exactly (zero-order hold on the inputs via
``scipy.signal.cont2discrete``, process noise by Van Loan's method, once per sample period for
every level: it is linear in the PSDs); the bellow force over a period is the mean of the two
pressure samples. The mass is not a state of this filter: in the release transient its
effect cannot be separated from k_a through d (a two-parameter fit converged to m = 790 kg,
k_a = 5500 N/m); the separate fit of item 6 fits the start's net force and velocity as
unknowns of their own for that reason, and d carries what is left.

Defaults (smooth road): tuned on the paper scenario through the daemon's measurement path
(10 um heights, 10 Pa pressure), proposed controller and CFC at 1000, 500 and 200 Hz, by
varying each knob by factors of 2 to 10 around the values below (``tests/sim/
test_sensor_path.py`` asserts the acceptance numbers). Measured at 500 Hz, proposed controller
(valve total variation relative to the full-state run; body-velocity error relative to the RMS
true velocity): the defaults give 1.15x and 1.9 %, the slowest error pole is at 16 rad/s. A
body filter at 100 rad/s: 1.29x and 11 % more saturated samples; a wheel filter at 300 rad/s:
1.52x (the wheel height reaches the body velocity with the gain c_a / m_s); no height
conditioning: 1.43x. The road jerk PSD trades the wheel-height error (21 um RMS after 2 s with
50 m^2/s^5, 47 um with 5) against noise (1.21x with 500); 30 and 100 left CFC at 200 Hz with
12 to 23 % fewer saturated samples than its full-state run, 50 within 6 %. The design
variances are per sample, so the filter becomes slower at lower rates, as the quantisation
noise per unit bandwidth grows. These values make the smooth level (level 0) below, which is
exactly this filter.

Rough roads: the road model
---------------------------
ISO 8608 gives the one-sided displacement PSD over the spatial frequency n (cycles/m) as
G_d(n) = G_d(n0) (n / n0)^-2, n0 = 0.1 cycles/m, G_d(n0) = 16e-6 m^3 (class A) times 4 per
class. Driven at V, the temporal frequency is f = V n and the one-sided PSD over f is
G_z(f) = G_d(f / V) / V = G_d(n0) n0^2 V / f^2 (m^2/Hz). The road *velocity* then has the
one-sided PSD (2 pi f)^2 G_z(f) = 4 pi^2 G_d(n0) n0^2 V: white. A white noise w with
E[w(t) w(t + tau)] = q delta(tau) has the one-sided PSD 2 q, so the rough road's velocity is
white with the intensity (two-sided PSD)

    q = 2 pi^2 G_d(n0) n0^2 V            (:func:`iso8608_road_intensity_m2_s`)

(class A at 20 m/s: 6.3e-5 m^2/s; C: 1.0e-3). The standard's band is n_l = 0.011 to n_h = 2.83
cycles/m (the tire envelops shorter waves); the shaping filter
rho / w_r = w_h / ((s + w_l)(s + w_h)) with w_l,h = 2 pi V n_l,h has |rho|^2 = q / w^2 between
them (the ISO slope), is flat below w_l (a bounded road height) and falls with w^-4 above w_h
(the road velocity is not white up to the sample rate: at 500 Hz a white road velocity moves
the road 250 um per sample on class A at 10 m/s where the band-limited road moves 84 um).
``speed_m_s`` sets the band edges; configured at 20 m/s they cost nothing measurable on roads
driven at 10 or 30 m/s (class C at 10 and 30 m/s: wheel error 2.4 / 3.7 % against 2.3 / 3.5 %
with the true speed).

The road levels
---------------
The filter runs at one of the levels of :attr:`ModelBasedEstimatorSettings.
road_intensities_m2_s`: level 0 is the smooth road (q = 0, the tuning above), the others the
rough road with q in half ISO classes (factor 2) at ``speed_m_s``, from class A / 64 to 2 E by
default (class A is level 7, C level 11), so a fixed class (``road_class = "C"``) is exactly
one of them. A rough level corrects the wheel with its *raw* height, with the design variance
``rough_wheel_height_variance_m2`` plus the sensor's: through the lags the wheel hop is not
visible (class C at 20 m/s with the class's q, proposed_road at 500 Hz: wheel error 60 % with
the lagged wheel height, 14 % with a 300 rad/s lag and 1e-10 m^2, 3 % raw). 1e-10 m^2 rather
than 1e-9 (wheel error 6 %) or the quantisation's 8e-12 (valve total variation 1.9x the
full-state run's on class C, 14x on class A at 10 m/s, against 1.0x and 1.3x). The body keeps
its lags: corrected with its raw height too, the valve's total variation was 7.3x the
full-state run's on class A at 10 m/s. On the paper's sine road the raw wheel height costs the
proposed controller 10-15x total variation, which is why the smooth level stays the default and
the level is chosen online.

Adapting the level to the road
------------------------------
With ``road_class = "adaptive"`` (default) the level follows the road by covariance matching.
Under a fixed gain K the smooth level's prediction error e obeys e(k+1) = A (I - K H) e(k)
+ w(k), so its covariance is linear in the process noise: a rough road of intensity q adds
q P1 with P1 = F P1 F' + Q1 (F = A (I - K H), Q1 the discretised rough road of unit
intensity), and the one-step prediction error of the raw wheel height, nu = z_u - z_u^-, has
E[nu^2] = S sigma^2 + q P1[z_u, z_u] (sigma^2: the sensors' variance, quantisation and
``height_noise_m``; ``FilterDesign.wheel_innovation_sensitivity_s``). S is what the noise
puts into nu, the noise itself and the filter's own response to it (``StepTables.
noise_sensitivity``, from the impulse responses: 2.3, 1.7 and 1.4 at 200, 500 and 1000 Hz);
with S = 1, as before, 0.1 mm of configured height noise on a car at rest kept the filter on
the smooth level 38-55 % of the time, with S 96 %. So q_hat = (<nu^2> - S sigma^2) /
P1[z_u, z_u], with <nu^2> an exponential average over ``road_adaptation_time_s`` (started as a
running mean).
Measured through the sensor path (proposed_road, 500 Hz, after 2 s) the prediction is within
2-5 % of the measured E[nu^2] on classes A-C, and the median q_hat is 0.96x (A at 10 m/s) and
0.95x (C at 20 m/s) of the road's q; on the paper road it is 1/1000 of class A at 20 m/s. The
level is the one nearest q_hat (in log2), changed only when q_hat leaves the current level's
half step by more than ``road_level_hysteresis`` steps.

Only the smooth level's error says this: a rough level tracks the wheel, and its own
prediction error sits at a floor (8 um RMS on the paper road, 8 um on class A at 10 m/s,
22 um on class C at 20 m/s) that cannot tell a class A road from the paper's sine road. So
while a rough level runs, a copy of the smooth-level filter (started from the estimate when
the level left 0) runs beside it only to produce nu; on the way back to level 0 the rough
road's height and velocity are folded into the smooth road's.

Bumps: on a flat road a bump starts from level 0, and the 0.2 s average needs 32 ms to leave
it (5 cm x 2 m bump at 5 m/s, open loop) while the smooth level lags the wheel. A second
average over ``road_onset_time_s`` (5 ms) that rises above ``road_onset_ratio`` (16) times the
slow one and asks for a higher level takes the slow one there at once (for a narrow-band
Gaussian nu the fast power exceeds 16x its mean with a probability of about e^-16: stationary
roads do not trigger it): 20 ms on that bump. In closed loop, 8 cm x 2 m bump at 5 m/s,
proposed_road at 500 Hz, Wk of the sensor path over the full-state run's: 1.142 with the
0.2 s average alone, 1.075 with the onset rule; 5 cm x 2 m: 1.192 -> 0.980.

Adaptation starts ``road_adaptation_delay_s`` (0.25 s) after a (re)start: until the filter
has forgotten its start, its own convergence looks like a rough road (the paper's release at
0.07-0.19 s took it to level 1 and raised the valve's total variation from 1.15x to 1.6x the
full-state run's). The smooth level's sensitivity P1 has reached its steady state by then
(0.98 of it after 0.2 s from a zero error at 1000, 500 and 200 Hz).

A saturated pressure sensor
---------------------------
The pressure sensor reports ``pressure_sensor_minimum_pa`` .. ``pressure_sensor_maximum_pa``
(the DBC's gauge range, -204000 .. 1368000 Pa; the range is checked on the gauge reading,
the controllers' deviation plus the static-pressure reference passed to ``update``).
On the 5 and 8 cm bumps the controllers vent the bellow to
-2.8e5 .. -5.4e5 Pa; taking the clipped value for the force left 400-1000 N unexplained, and
the body velocity error reached 30-60 % (d and k_a absorbed the force and were wrong after
the bump). A sample at a range limit now switches to gains (designed per level) in which the
force beyond the limit F_x is a random walk acting on body and wheel, d holds (a constant
F_x, d and road offset could not be told apart) and the raw body height is used as well
(design variance ``saturated_body_height_variance_m2`` plus the sensor's: through the body's
lags F_x came out with the wrong sign); k_a is not identified and the level is not adapted
meanwhile (the force is not known). Back in range, F_x is 0 again. 5 cm x 2 m bump at 5 m/s:
body error 29 % -> 3 %, Wk ratio 2.17 -> 0.98. The mode holds ``saturated_hold_s`` (0.05 s)
after the last saturated sample: where the valve works against the limit (CFC holding the body
at x_d = 0 on a 5 cm kerb, proposed_road on a 7 cm table-top hump) the reading touches it
every few periods, and switching between the two gain sets at every touch was unstable (a
switched system of two stable filters): the velocity estimates ran away to 1e11..1e30 m/s while
the plant did not (``tests/sim/test_sensor_path.py``). With the hold: 17 % and 5 % body error;
the built-in suite's sensor path unchanged within 1 % but the 8 cm bumps (their body error at
most 16 % instead of 31 %).

Bump stops
----------
A physical corner meets its jounce and rebound stops beyond its free travel; their force
F_e(d) (:mod:`pneusus_hil.estimation.bump_stops`, the corner's gaps and rates:
``compression_stop_gap_m``, ``rebound_stop_gap_m``, ``bump_stop_stiffness_n_m``,
``bump_stop_cubic_stiffness_n_m3``; rates 0 by default, the paper corner has none) enters the
prediction as a known force of the measured deflection, as k_a's does below, and the mass fit
and the body force of the estimate carry it too. Unknown to the model, a stop contact of 1-2 cm
(10-20 kN) is a force the filter attributes to d and the road over the next 0.1-0.3 s: through
the sensor path on the physical corner (passive, 500 Hz, 3 m long obstacles at 8 m/s) the
body-velocity error was 17.6 % on a 12 cm bump and 20.4 % in a 10 cm pothole, and is 1.4 % and
1.0 % with the stops known (``tests/estimation/test_bump_stops.py``); over the 27 roads of
``scenarios/suite-robustness-physical.toml`` (proposed_road and LQR, 500 Hz) the median error
fell from 12.5-14.0 % to 6.0-6.2 %. The daemon's ``[estimator]`` takes the stops of its
``[static_pressure]`` table (the corner's data sheet) when that is ``estimated`` and the
``[estimator]`` table names none of the four fields.

The identified k_a enters the prediction as k_a times the *measured* deflection of the last
sample (the estimate's where a height was rejected), an input rather than a feedback of the
filter's own state, so the error dynamics stay those the gain was designed for whatever k_a the
identification reaches (it reaches its bound of 16,000 N/m at the start of a kerb, where d
carries the transient; measured neutral on the built-in suite, within 0.3 %).

Cost
----
Per sample period 17 levels x (in range, saturated) are designed: one discretisation, the
Riccati equations by the structure-preserving doubling algorithm (:func:`prior_covariance`,
under a millisecond each, where ``scipy.linalg.solve_discrete_are`` took 2-50 ms) and the
Lyapunov equation by Smith's doubling: 40-100 ms on this machine (the smooth-road filter alone
took 5-10 ms), at the first sample with a new period unless :meth:`ModelBasedEstimator.
prepare` did it before. Each update is one matrix-vector product of the augmented state, plus
one more for the smooth-level copy on a rough level, plus the mass identification's sample
(and its fit, about 0.2 ms, once every ``block_periods``): medians of 20 us (paper road, smooth
level) and 27.5 us (ISO C, rough) per update at 500 Hz here, p99 64-164 us with the fits
(``benchmarks/estimator_roads.py timing``; 24 / 31 us before the codec and estimator work of
issue 12, item 6, and without the mass identification).

Validity and restarts
---------------------
The heights are also run through a :class:`VelocityEstimator` (its settings:
``kinematic``): it decides whether a sample is accepted (plausibility, innovation, gaps) and
when the estimate is settled, and it initialises this filter. A rejected height is replaced by
the model's prediction in its filter chain and gets no correction; a pressure that is not
finite or beyond ``maximum_abs_pressure_pa`` holds the last one. Whenever the kinematic filter
restarts an axis, this filter restarts from the kinematic estimate (heights, velocities;
disturbance, road offset and k_a at their initial values). :meth:`ModelBasedEstimator.restart`
does the same on request: the daemon calls it when the controller engages, because a plant
emulator that is frozen during its pre-roll (or any plant not moving as the model says) leaves
a disturbance estimate that is wrong for the run. And it restarts by itself, counted in
``implausible_restarts``, when its estimate leaves what a corner can do (the body height
``implausible_height_residual_m`` from the accepted measurement or the body velocity beyond
``implausible_velocity_m_s``): a safety net under the filter, which should never need it (the
saturated mode's switching once did; ``tests/sim/test_sensor_path.py``). The smooth-road
detector that runs beside a rough level restarts from the estimate on the same test, and a
period whose arithmetic fails (an overflow, a value out of a function's domain) restarts the
model, counted in ``numeric_restarts``: on an 11 Hz wheel hop of a physical corner (3.7 cm
sine) the detector once fed a cubic stop force of its own deflection back into itself, its
innovation power overflowed and the daemon stopped with an internal failure
(``tests/estimation/test_wheel_hop.py``).

The class is pure: no clock, no I/O; the gains are designed once per distinct sample period
(cached per microsecond, at most ``DESIGN_CACHE_SIZE`` entries).
"""

from __future__ import annotations

import math

import numpy as np
from mypy_extensions import mypyc_attr

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.estimation.mass import MassIdentifier
from pneusus_hil.estimation.model_design import (
    ADAPTIVE,
    BODY_HEIGHT,
    BODY_VELOCITY,
    DISTURBANCE,
    EXCESS_FORCE,
    MODEL_STATES,
    ROAD_HEIGHT,
    ROAD_VELOCITY,
    ROUGH_HEIGHT,
    ROUGH_VELOCITY,
    WHEEL_HEIGHT,
    WHEEL_VELOCITY,
    FilterDesign,
    ModelBasedEstimatorSettings,
)
from pneusus_hil.estimation.model_step import FilterState, StepTables
from pneusus_hil.estimation.velocity import (
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
)

DESIGN_CACHE_SIZE = 4
"""Most distinct sample periods whose designs are kept."""


@mypyc_attr(allow_interpreted_subclasses=True)  # tests subclass it to fail a period
class ModelBasedEstimator:
    """Heights, velocities and more from both heights and the bellow pressure (module doc).

    Args:
        settings: model and tuning; default :class:`ModelBasedEstimatorSettings`.
        kinematic: settings of the kinematic filter that validates the heights and says when
            the estimate is settled (:class:`VelocityEstimatorSettings`).
    """

    def __init__(
        self,
        settings: ModelBasedEstimatorSettings | None = None,
        kinematic: VelocityEstimatorSettings | None = None,
    ) -> None:
        self.settings = settings if settings is not None else ModelBasedEstimatorSettings()
        self.kinematic = VelocityEstimator(kinematic)
        self._designs: dict[int, StepTables] = {}
        self._current_tables: StepTables | None = None
        self._intensities = self.settings.road_intensities_m2_s
        self._adaptive = self.settings.road_class == ADAPTIVE
        self._bump_stops = self.settings.has_bump_stops
        self.reset()

    # --- public API ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything; the next valid samples start both filters again."""
        self.kinematic.reset()
        self._filter: FilterState | None = None
        self._detector: FilterState | None = None
        self._started = False
        self._kinematic_starts = 0
        self.implausible_restarts = 0
        """Times the model restarted because its estimate left what a corner can do."""
        self.numeric_restarts = 0
        """Times the model restarted because a period's arithmetic failed (overflow, a value
        out of a function's domain): never seen since the stops' force is an input."""
        self._mass_identifier: MassIdentifier | None = None
        self._mass_enabled = self.settings.mass.enabled
        self._mass_correction = 0.0
        self._accepted = (False, False)
        """Whether the kinematic filter accepted the latest body and wheel heights."""
        self._pressure_pa = 0.0
        self._static_pressure_pa = 0.0
        self._level = self.settings.start_level
        self._innovation_power_m2 = 0.0
        self._onset_power_m2 = 0.0
        self._innovation_samples = 0
        # Set by every start (:meth:`_start`); read only once the model has started.
        self._state: list[float] = []
        self._gap_s = 0.0
        self._stiffness_n_m = 0.0
        self._stiffness_information = 0.0
        self._deflection_m = 0.0
        self._saturated_hold_steps = 0
        self._output_height_m = 0.0
        self._steps_since_start = 0

    @property
    def rejected_body_samples(self) -> int:
        """Body heights the kinematic filter rejected since the last reset."""
        return self.kinematic.rejected_body_samples

    @property
    def rejected_wheel_samples(self) -> int:
        """Wheel heights the kinematic filter rejected since the last reset."""
        return self.kinematic.rejected_wheel_samples

    @property
    def stiffness_n_m(self) -> float:
        """The identified pneumatic stiffness k_a in N/m (0 before the first start)."""
        return self._stiffness_n_m if self._started else 0.0

    @property
    def body_disturbance_m_s2(self) -> float:
        """The body disturbance estimate d in m/s^2."""
        return self._state[DISTURBANCE] if self._started else 0.0

    @property
    def road_height_m(self) -> float:
        """The road height estimate z_r in m (relative to the static tire deflection)."""
        return self._state[ROAD_HEIGHT] + self._state[ROUGH_HEIGHT] if self._started else 0.0

    @property
    def excess_bellow_force_n(self) -> float:
        """The estimated bellow force beyond a saturated pressure sensor F_x in N (0 while the
        pressure is in the sensor's range)."""
        return self._state[EXCESS_FORCE] if self._started else 0.0

    @property
    def settled(self) -> bool:
        """The latest estimate is settled (both heights ran on accepted samples for the
        kinematic filter's settling time since their last start)."""
        return self.kinematic.settled

    @property
    def road_level(self) -> int:
        """The road level the filter runs at (0: the smooth road)."""
        return self._level

    @property
    def road_intensity_m2_s(self) -> float:
        """The rough-road intensity q (m^2/s) of the level the filter runs at."""
        return self._intensities[self._level]

    @property
    def estimated_road_intensity_m2_s(self) -> float:
        """The road intensity q (m^2/s) the innovation indicates (0 before it has data)."""
        tables = self._current_tables
        if tables is None or not self._adaptive:
            return 0.0
        excess = self._innovation_power_m2 - (
            self.settings.measurement_variance_m2 * tables.noise_sensitivity)
        return max(0.0, excess / tables.sensitivity_s)

    def design(self, dt_s: float, level: int = 0) -> FilterDesign:
        """The filter design of road ``level`` for the sample period ``dt_s`` (cached)."""
        return self._tables(dt_s).designs[level]

    def prepare(self, dt_s: float) -> None:
        """Design every level for the sample period ``dt_s`` now (30-100 ms here), so that
        the first :meth:`update` with it does not (a real-time loop calls this before it
        starts)."""
        self._tables(dt_s)

    def update(
        self, body_height_m: float, wheel_height_m: float, dt_s: float,
        bellow_pressure_pa: float = math.nan, static_pressure_pa: float = 0.0,
    ) -> VelocityEstimate:
        """Take one sample (heights in m, pressure in Pa), ``dt_s`` seconds after the previous.

        ``bellow_pressure_pa`` is the controllers' pressure (deviation from the static one);
        ``static_pressure_pa`` the reference it was taken from, so that the sensor's range
        (a gauge range) is checked on the reading itself.

        The argument order extends :meth:`VelocityEstimator.update`. A period in which the
        kinematic filter rejects both heights (NaN for a lost frame) holds the estimate and
        accumulates the time, as that filter does; the next accepted sample predicts over the
        whole gap, one design period at a time. An implausible pressure holds the last one.
        """
        kinematic = self.kinematic
        body_accepted, wheel_accepted = self._accepted = kinematic.step(
            body_height_m, wheel_height_m, dt_s)
        self._static_pressure_pa = static_pressure_pa
        plausible = abs(bellow_pressure_pa) <= self.settings.maximum_abs_pressure_pa
        pressure_pa = bellow_pressure_pa if plausible else self._pressure_pa
        if kinematic.initialised and kinematic.starts != self._kinematic_starts:
            self._start(self._kinematic_estimate(), pressure_pa)
        elif self._started and math.isfinite(dt_s) and dt_s >= kinematic.settings.minimum_dt_s:
            if body_accepted or wheel_accepted:
                heights = (
                    body_height_m if body_accepted else None,
                    wheel_height_m if wheel_accepted else None,
                )
                periods = max(1, round((self._gap_s + dt_s) / dt_s))
                self._gap_s = 0.0
                try:
                    for _ in range(periods - 1):
                        self._step((None, None), self._pressure_pa, dt_s)
                    self._step(heights, pressure_pa, dt_s)
                except (ArithmeticError, ValueError):  # a safety net, as the implausible one
                    self.numeric_restarts += 1
                    self._start(self._kinematic_estimate(), pressure_pa)
            else:
                self._gap_s += dt_s
        return self._estimate()

    def restart(self) -> VelocityEstimate:
        """Restart the model part from the kinematic estimate of the latest sample.

        The flags (accepted, settled) stay those of that sample. Before both heights have
        been accepted once, nothing restarts and the kinematic estimate is returned.
        """
        if self.kinematic.initialised:
            self._start(self._kinematic_estimate(), self._pressure_pa)
        return self._estimate()

    # --- internals -----------------------------------------------------------------------
    def _kinematic_estimate(self) -> VelocityEstimate:
        """The kinematic filter's estimate of the latest sample (built only when needed)."""
        return self.kinematic.estimate(*self._accepted)

    def _tables(self, dt_s: float) -> StepTables:
        current = self._current_tables
        if current is not None and current.dt_s == dt_s:  # every period of a fixed-rate loop
            return current
        key = round(dt_s * 1e6)
        tables = self._designs.get(key)
        if tables is None:
            if len(self._designs) >= DESIGN_CACHE_SIZE:
                del self._designs[next(iter(self._designs))]
            tables = StepTables(self.settings, dt_s)
            self._designs[key] = tables
        self._current_tables = tables
        return tables

    def _start(self, kinematic: VelocityEstimate, pressure_pa: float) -> None:
        order = self.settings.filter_order
        body, wheel = kinematic.body_height_m, kinematic.wheel_height_m
        state = [0.0] * MODEL_STATES
        state[BODY_HEIGHT] = body
        state[BODY_VELOCITY] = kinematic.body_velocity_m_s
        state[WHEEL_HEIGHT] = wheel
        state[WHEEL_VELOCITY] = kinematic.wheel_velocity_m_s
        state[ROAD_HEIGHT] = wheel
        state[ROAD_VELOCITY] = kinematic.wheel_velocity_m_s
        self._state = state + [body] * order + [wheel] * order
        self._filter = FilterState([*self._state, 0.0, 0.0, 0.0],
                               [[body] * order, [wheel] * order])
        self._detector = None
        self._level = self.settings.start_level
        self._innovation_power_m2 = 0.0
        self._onset_power_m2 = 0.0
        self._innovation_samples = 0
        self._pressure_pa = pressure_pa
        self._stiffness_n_m = 0.0
        self._stiffness_information = 0.0
        self._deflection_m = body - wheel
        self._saturated_hold_steps = 0
        if self._mass_identifier is not None:  # the mass holds; the fit starts afresh
            self._mass_identifier.restart()
            self._mass_correction = self._mass_identifier.correction
        self._output_height_m = body
        self._steps_since_start = 0
        self._gap_s = 0.0
        self._started = True
        self._kinematic_starts = self.kinematic.starts

    def _step(self, heights: tuple[float | None, float | None], pressure_pa: float,
              dt_s: float) -> None:
        s = self.settings
        tables = self._tables(dt_s)
        main = self._filter
        assert main is not None
        bellow_n = s.bellow_area_m2 * 0.5 * (self._pressure_pa + pressure_pa)
        gauge_pa = pressure_pa + self._static_pressure_pa
        saturated = not (s.pressure_sensor_minimum_pa < gauge_pa
                         < s.pressure_sensor_maximum_pa)
        if saturated:  # the mode holds a while after the last saturated sample
            self._saturated_hold_steps = tables.saturated_hold_steps
        elif self._saturated_hold_steps > 0:
            self._saturated_hold_steps -= 1
            saturated = True
        acquiring = self._steps_since_start < len(tables.acquisition)
        if saturated:
            gain = tables.saturated_gains[self._level]
        elif acquiring:
            gain = tables.acquisition[self._steps_since_start]
        else:
            gain = tables.gains[self._level]
        stiffness_force_n = self._stiffness_n_m * self._deflection_m
        if self._bump_stops:  # known like F_k: F_e acts up on the body where F_k acts down
            stiffness_force_n -= s.bump_stop_force_n(self._deflection_m)
        state, innovation = main.step(tables, gain, heights, bellow_n, stiffness_force_n,
                                      saturated, self._mass_correction_m_s2(self._state, bellow_n))
        if state is None or self._implausible(state, heights[0]):
            if state is not None:
                self.implausible_restarts += 1
            self._start(self._kinematic_estimate(), pressure_pa)  # defensive: bounded inputs
            return
        previous_velocity = self._state[BODY_VELOCITY]
        self._state = state
        body, wheel = heights
        self._deflection_m = (  # measured where both heights are, else the estimate's
            (state[BODY_HEIGHT] if body is None else body)
            - (state[WHEEL_HEIGHT] if wheel is None else wheel))
        adapting = self._adaptive and self._steps_since_start >= tables.adaptation_delay_steps
        if adapting and self._adapt(tables, innovation, heights, bellow_n, stiffness_force_n,
                                    saturated):
            self._state = main.extended[:-3]  # the rough road was folded
        self._pressure_pa = pressure_pa
        self._steps_since_start += 1
        if not saturated:  # d holds while saturated, and k_a is identified from d
            self._identify_stiffness(tables)
        if self._mass_enabled:
            self._identify_mass(heights, pressure_pa, saturated, dt_s)
        self._output_height_m += 0.5 * dt_s * (previous_velocity + self._state[BODY_VELOCITY])
        self._output_height_m += tables.blend * (self._state[BODY_HEIGHT] - self._output_height_m)

    def _implausible(self, state: list[float], body_height_m: float | None) -> bool:
        """The estimate has left what a corner can do: the body height further than
        ``implausible_height_residual_m`` from the accepted measurement, or the body velocity
        beyond ``implausible_velocity_m_s`` (the worst seen through the sensor path at 500 Hz:
        2.2 mm and 0.53 m/s on the robustness suite, 12 mm and 1.3 m/s on its physical
        variant's 12 cm bumps, where the body hits the bump stops). The wheel is not judged:
        on a deep pothole at speed its true velocity reaches metres a second."""
        s = self.settings
        return abs(state[BODY_VELOCITY]) > s.implausible_velocity_m_s or (
            body_height_m is not None
            and abs(state[BODY_HEIGHT] - body_height_m) > s.implausible_height_residual_m
        )

    def _adapt(self, tables: StepTables, innovation: float | None,
               heights: tuple[float | None, float | None], bellow_n: float,
               stiffness_force_n: float, saturated: bool) -> bool:
        """Follow the road: covariance matching on the smooth-road filter's raw wheel-height
        prediction error, then the level nearest the estimated intensity (module doc). While
        the pressure sensor is saturated the bellow force is not known, so the prediction
        error says nothing about the road: the level holds. Returns whether the main
        filter's state changed (the rough road folded into the smooth one)."""
        main = self._filter
        assert main is not None
        if self._level:
            detector = self._detector
            assert detector is not None
            gain = (tables.saturated_gains if saturated else tables.gains)[0]
            state, innovation = detector.step(
                tables, gain, heights, bellow_n, stiffness_force_n, saturated,
                self._mass_correction_m_s2(detector.extended, bellow_n))
            if state is None or self._implausible(state, heights[0]):
                # defensive: restart the detector from the estimate (a smooth-road filter
                # far off a rough road's wheel would otherwise feed its power unbounded)
                self._detector, innovation = self._smooth_copy(main), None
        if innovation is None or saturated:
            return False
        power = innovation * innovation
        # Exponential averages that start as running means (no bias towards the initial 0).
        self._innovation_samples += 1
        start = 1.0 / self._innovation_samples
        self._innovation_power_m2 += max(tables.adaptation_weight, start) * (
            power - self._innovation_power_m2)
        self._onset_power_m2 += max(tables.onset_weight, start) * (power - self._onset_power_m2)
        level = self._selected_level(tables, self._innovation_power_m2)
        if self._onset_power_m2 > self.settings.road_onset_ratio * self._innovation_power_m2:
            onset = self._selected_level(tables, self._onset_power_m2)
            if onset > level:  # an abrupt rise (a bump): follow it now
                self._innovation_power_m2 = self._onset_power_m2
                level = onset
        if level == self._level:
            return False
        folded = False
        if self._level == 0:
            self._detector = main.copy()
        elif level == 0:
            self._detector = None
            self._fold_rough_road(main)
            folded = True
        self._level = level
        return folded

    def _selected_level(self, tables: StepTables, power_m2: float) -> int:
        """The level for the intensity that the innovation power ``power_m2`` indicates:
        unchanged while it stays within half a level step plus the hysteresis of the current
        level's intensity (in log2)."""
        excess = power_m2 - self.settings.measurement_variance_m2 * tables.noise_sensitivity
        intensities = self._intensities
        lowest = intensities[1]
        if excess <= 0.0:
            position = -math.inf
        else:
            position = math.log2(excess / tables.sensitivity_s / lowest) + 1.0
        # Level k >= 1 sits at position k; the smooth road at 0 (half the lowest level).
        if abs(position - self._level) <= 0.5 + self.settings.road_level_hysteresis:
            return self._level
        if position == -math.inf:
            return 0
        return min(max(round(position), 0), len(intensities) - 1)

    def _smooth_copy(self, main: FilterState) -> FilterState:
        copy = main.copy()
        self._fold_rough_road(copy)
        return copy

    @staticmethod
    def _fold_rough_road(main: FilterState) -> None:
        """Move the rough road into the smooth road's states (the total is unchanged): the
        smooth level does not correct the rough ones."""
        x = main.extended
        x[ROAD_HEIGHT] += x[ROUGH_HEIGHT]
        x[ROAD_VELOCITY] += x[ROUGH_VELOCITY]
        x[ROUGH_HEIGHT] = x[ROUGH_VELOCITY] = 0.0

    def _identify_stiffness(self, tables: StepTables) -> None:
        """One recursive least-squares step of k_a on d ~ -(k_a - k_a_hat) (z_s - z_u) / m_s
        (``tables``: those of the period's sample period)."""
        s = self.settings
        forgetting = tables.forgetting
        regressor = -(self._state[BODY_HEIGHT] - self._state[WHEEL_HEIGHT]) / s.sprung_mass_kg
        self._stiffness_information = forgetting * self._stiffness_information + regressor**2
        floor = tables.information_floor
        step = regressor * self._state[DISTURBANCE] / max(self._stiffness_information, floor)
        self._stiffness_n_m = min(
            max(self._stiffness_n_m + step, s.minimum_stiffness_n_m), s.maximum_stiffness_n_m
        )

    def _identify_mass(self, heights: tuple[float | None, float | None], pressure_pa: float,
                       saturated: bool, dt_s: float) -> None:
        """One sample into the mass identification (:mod:`pneusus_hil.estimation.mass`): the
        measured heights (the estimate where one was rejected) and the pressure (while the
        sensor is saturated, the bellow force estimated beyond it); then the correction the
        model carries, m_nom / m_hat - 1, low-passed with ``correction_time_s``."""
        identifier = self._mass_identifier
        if identifier is None or identifier.dt_s != dt_s:
            s = self.settings
            identifier = self._mass_identifier = MassIdentifier(
                s.mass, s.sprung_mass_kg, s.suspension_stiffness_n_m,
                s.suspension_damping_n_s_m, s.bellow_area_m2, dt_s)
        body_m, wheel_m = heights
        if body_m is None or wheel_m is None or saturated:
            x = self._state
            body_m = x[BODY_HEIGHT] if body_m is None else body_m
            wheel_m = x[WHEEL_HEIGHT] if wheel_m is None else wheel_m
            if saturated:
                pressure_pa += x[EXCESS_FORCE] / self.settings.bellow_area_m2
        if self._bump_stops:  # the fit's balance holds A P; the stops' force enters as one
            pressure_pa += (self.settings.bump_stop_force_n(body_m - wheel_m)
                            / self.settings.bellow_area_m2)
        identifier.update(body_m, wheel_m, pressure_pa)
        # The fit moves once a block; the correction follows it smoothly, so a block's step
        # never reaches the estimate (and the controller's differences) as a step.
        self._mass_correction += identifier.smoothing * (
            identifier.correction - self._mass_correction)

    def _body_force_n(self, state: list[float] | np.ndarray, bellow_n: float,
                      deflection_m: float | None = None) -> float:
        """The nominal model's force on the body (N) in ``state`` with the bellow force
        ``bellow_n`` (the force beyond a saturated sensor added): bellow minus suspension.
        The stops' force is that of ``deflection_m`` (m) where it is given, else of the
        state's deflection."""
        s = self.settings
        suspension_n = (
            (s.suspension_stiffness_n_m + self._stiffness_n_m)
            * (state[BODY_HEIGHT] - state[WHEEL_HEIGHT])
            + s.suspension_damping_n_s_m * (state[BODY_VELOCITY] - state[WHEEL_VELOCITY])
        )
        force_n = (bellow_n + state[EXCESS_FORCE]) - suspension_n
        if self._bump_stops:
            force_n += s.bump_stop_force_n(state[BODY_HEIGHT] - state[WHEEL_HEIGHT]
                                           if deflection_m is None else deflection_m)
        return force_n

    def _mass_correction_m_s2(self, state: list[float] | np.ndarray, bellow_n: float) -> float:
        """The identified mass's known body acceleration over a period from ``state`` (m/s^2):
        the model's body force times m_nom / m_hat - 1, over m_nom. The stops' part of that
        force is the measured deflection's (an input, as in ``stiffness_force_n``): of the
        state's own deflection it was a cubic feedback that an explicit step cannot hold (a
        smooth-road detector far off an 11 Hz wheel hop grew without bound)."""
        correction = self._mass_correction
        if not correction:
            return 0.0
        return (correction * self._body_force_n(state, bellow_n, self._deflection_m)
                / self.settings.sprung_mass_kg)

    @property
    def mass_kg(self) -> float:
        """The identified sprung mass in kg (the nominal one until it is identified)."""
        identifier = self._mass_identifier
        return self.settings.sprung_mass_kg if identifier is None else identifier.mass_kg

    @property
    def carried_mass_kg(self) -> float | None:
        """The sprung mass in kg the model carries now, m_nom / (1 + its low-passed correction):
        what the controllers are told (None without the mass identification: they keep their
        nominal mass). It follows the identified mass smoothly (``correction_time_s``) and is
        the nominal one until the first fit."""
        if self._mass_identifier is None:
            return None
        return self.settings.sprung_mass_kg / (1.0 + self._mass_correction)

    def _estimate(self) -> VelocityEstimate:
        """The estimate of the latest sample: the model's, or the kinematic one before the
        model has started."""
        if not self._started:
            return self._kinematic_estimate()
        s = self.settings
        x = self._state
        body_n = self._body_force_n(x, s.bellow_area_m2 * self._pressure_pa)
        tire_n = s.tire_stiffness_n_m * (x[WHEEL_HEIGHT] - x[ROAD_HEIGHT] - x[ROUGH_HEIGHT])
        tire_n += s.tire_damping_n_s_m * (x[WHEEL_VELOCITY] - x[ROAD_VELOCITY]
                                          - x[ROUGH_VELOCITY])
        body_accepted, wheel_accepted = self._accepted
        return VelocityEstimate(  # positional: a quarter cheaper than by keyword
            x[BODY_VELOCITY],  # body_velocity_m_s
            x[WHEEL_VELOCITY],  # wheel_velocity_m_s
            self._output_height_m,  # body_height_m
            x[WHEEL_HEIGHT],  # wheel_height_m
            (1.0 + self._mass_correction) * body_n / s.sprung_mass_kg
            + x[DISTURBANCE],  # body_acceleration
            (-body_n - tire_n) / s.unsprung_mass_kg,  # wheel_acceleration
            body_accepted,
            wheel_accepted,
            self.kinematic.settled,
        )


def estimator_for(
    parameters: ControllerParameters,
    kinematic: VelocityEstimatorSettings | None = None,
    settings: ModelBasedEstimatorSettings | None = None,
    period_s: float | None = None,
) -> ModelBasedEstimator:
    """The daemon's estimator for a controller: its nominal model, default tuning.

    ``settings`` (if given) replaces the tuning entirely; the daemon and the offline HIL
    reference both build their estimator here, so they run the same filter. With
    ``period_s`` the gains for that sample period are designed now
    (:meth:`ModelBasedEstimator.prepare`).
    """
    if settings is None:
        settings = ModelBasedEstimatorSettings.from_nominal(parameters.nominal)
    estimator = ModelBasedEstimator(settings, kinematic)
    if period_s is not None:
        estimator.prepare(period_s)
    return estimator
