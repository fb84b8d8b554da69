"""The PPF front end shared by every funnel controller, with a funnel that re-plans.

The front end turns the tracking error e1 = x1 - x_d(t) into what the first backstepping step
needs (paper eqs. 27-34, with the unit-consistent weight of CONTROL_NOTES change 2)::

    rho(t) = (rho_start - rho_inf) exp(-phi (t - t_start)) + rho_inf
    beta = e1 / rho,  z1 = S^-1(beta),  varsigma = dz1/de1
    velocity feedback  e1 rho'/rho - k1 z1 / varsigma   (alpha1 without x_d')
    coupling           rho^2 varsigma z1                  (enters alpha2)

and counts the samples in which e1 was on or outside the funnel (``funnel_touches``).

Modes (:class:`FunnelSettings`):

* ``paper``: the paper's funnel, t_start = 0 and rho_start = rho_0 for ever; beta is clamped
  just inside the edges for numerical safety, and near them varsigma and the coupling term grow
  without bound. On a road the valve cannot follow, e1 reaches the edge and the controller
  diverges (README, ISO 8608 class C).
* ``replanning`` (default; a departure from the paper): the funnel restarts around the present
  error instead of breaking. At the start of a step the funnel re-plans when

  1. e1 reaches ``trigger_fraction`` of the current bound on its side (kappa_upper rho above,
     kappa_lower rho below), or
  2. the valve command has been saturated while |e1| grew (whichever way it pushes, it is
     not correcting the error) for ``saturation_time_s``.

  The new plan starts now with rho_start = |e1| / (restart_fraction kappa_side), so e1 sits at
  ``restart_fraction`` of the new bound; it is never narrower than the current rho and never
  wider than ``maximum_rho_0_m``, and it decays again at the design rate phi to rho_inf. A plan
  therefore only widens the funnel, and the transform sees |beta| <= trigger_fraction kappa:
  it never sees e1 on or outside its bound. Only when the error exceeds the widest funnel is
  beta limited to that fraction (a saturated error, bounded gains) and the sample counted as a
  touch. Every re-plan is counted (``funnel_replans``).

  The fraction is 0.97, not 0.9: the paper scenario's own transient brings e1 to 0.948 of the
  bound at t = 0.1 s (ppf and proposed, 1000/500/200 Hz, measured), because rho_0 = 0.058 m is
  chosen just above x1(0) = 0.05 m; a 0.9 trigger re-planned there and changed the paper table
  by up to 13 %. On the paper scenario no re-plan happens, so both modes give the same run.

  The restart puts e1 back at the trigger fraction (``restart_fraction`` = ``trigger_fraction``
  by default): while |e1| outgrows the decaying funnel, the funnel is re-planned at every
  sample and widens continuously with |e1| / (0.97 kappa), so z1 and varsigma stay continuous
  and ``funnel_replans`` counts those samples. A lower restart fraction (hysteresis, discrete
  re-plans) makes z1 and varsigma jump at every re-plan; with 0.9 the road-ready controller
  chattered on the 8 cm x 10 m bump at 5 m/s (200 Hz: a re-plan every 20 ms, valve total
  variation 1,002 V, Wk +4.9 % against passive; with 0.97: 152 V, -50.9 %).

Beyond the widest funnel (``beyond_widest``, replanning mode only). A re-plan never widens
the funnel past ``maximum_rho_0_m``; a road that takes e1 further (on the physical corner a
12 cm x 3 m bump at 8 m/s lifts the body 10 cm above a road-following reference still at
0.6 cm) made the daemon's funnel supervision go SAFE although the controller was intact
(its transform is bounded there). With ``move_reference`` (default) a controller whose
reference moves shifts it instead, so that e1 stays at ``trigger_fraction`` of the widest
bound: the plan the reference stands for is re-planned like the funnel's
(:meth:`~pneusus_hil.control.reference.Reference.keep_error_within`; the funnel re-plans at
the widest bound on every such sample, which ``funnel_replans`` counts). The paper's constant
x_d cannot move: with it the funnel is touched as before, as with ``touch``. A reference
moved for longer than ``move_reference_limit_s`` (0.5 s; the longest move measured on every
suite and robustness road, both plants, is 96 ms, the physical 12 cm bump) stays put until e1
is back within 90 % of the reach by itself, so a controller that has lost the body (a
wrong-way valve, a runaway) still touches its funnel and the daemon's supervision still sees
it.

Bumpless start (:meth:`PpfFrontEnd.warm_start`, a controller's ``reset(initial_measurement,
...)``): instead of the designed funnel from rho_0 the plan continues from the rho it had at the
controller's last step, rebased to the new time origin, and decays from there at phi; at the
first update, in either mode, a present error beyond ``trigger_fraction`` of that bound widens
it exactly as a re-plan would (e1 at ``restart_fraction`` of the new bound), without counting a
re-plan. So after a SAFE episode or a controller switch the funnel is the one the controller
was holding, around the present error, not a fresh 58 mm transient; before any step the plan is
the designed one, so a first engagement at the scenario's initial state is the designed funnel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from mypy_extensions import mypyc_attr

from pneusus_hil.control.ppf import PerformanceFunction

if TYPE_CHECKING:
    from pneusus_hil.control.reference import Reference, ReferenceSample

FUNNEL_MODES: tuple[str, ...] = ("replanning", "paper")
BEYOND_WIDEST: tuple[str, ...] = ("move_reference", "touch")
REARM_FRACTION = 0.9
"""After a reference stopped moving (``move_reference_limit_s``), the share of the widest
funnel's reach e1 must be back within before the reference may move again (hysteresis: right
after a move e1 sits at the reach's edge)."""


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class FunnelSettings:
    """How the funnel reacts when e1 approaches its edge (SI).

    Attributes:
        mode: ``replanning`` (default) or ``paper`` (see the module docstring).
        trigger_fraction: fraction of the current bound at which the funnel re-plans (-), in
            (0, 1).
        restart_fraction: fraction of the new bound at which a re-plan puts e1 (-), in
            (0, trigger_fraction]; equal to it by default (continuous widening).
        maximum_rho_0_m: widest rho_start a re-plan may choose, m.
        saturation_time_s: time in s the command may stay saturated while |e1| grows before
            the funnel re-plans.
        beyond_widest: replanning mode, when e1 would pass ``trigger_fraction`` of the widest
            funnel: ``move_reference`` (default) shifts a road-following reference so that e1
            stays there (:attr:`PpfFrontEnd.error_limits_m`; a constant or sine reference
            cannot move and the funnel is touched), ``touch`` leaves the reference alone and
            the funnel is touched (the daemon's funnel supervision counts the touches).
        move_reference_limit_s: the longest the reference may be moved in consecutive
            periods, s; beyond it the reference stays where it is until e1 is back within 90 %
            of the widest funnel's reach by itself, so the funnel is touched and the daemon's funnel
            supervision still catches a controller that does not control the body.
    """

    mode: str = "replanning"
    trigger_fraction: float = 0.97
    restart_fraction: float = 0.97
    maximum_rho_0_m: float = 0.1
    saturation_time_s: float = 0.2
    beyond_widest: str = "move_reference"
    move_reference_limit_s: float = 0.5

    def __post_init__(self) -> None:
        if self.mode not in FUNNEL_MODES:
            raise ValueError(
                f"the funnel mode must be one of {', '.join(FUNNEL_MODES)}, not {self.mode!r}"
            )
        if not 0.0 < self.trigger_fraction < 1.0:
            raise ValueError(
                f"the re-plan fraction must lie in (0, 1), not {self.trigger_fraction!r}"
            )
        if not 0.0 < self.restart_fraction <= self.trigger_fraction:
            raise ValueError(
                f"the restart fraction must lie in (0, {self.trigger_fraction!r}] (the trigger), "
                f"not {self.restart_fraction!r}"
            )
        if not (math.isfinite(self.maximum_rho_0_m) and self.maximum_rho_0_m > 0.0):
            raise ValueError(f"the widest funnel must be positive, not {self.maximum_rho_0_m!r} m")
        if not (math.isfinite(self.saturation_time_s) and self.saturation_time_s > 0.0):
            raise ValueError(
                f"the saturation time must be positive, not {self.saturation_time_s!r} s"
            )
        if not (math.isfinite(self.move_reference_limit_s) and self.move_reference_limit_s > 0):
            raise ValueError(f"move_reference_limit_s must be positive, not "
                             f"{self.move_reference_limit_s!r} s")
        if self.beyond_widest not in BEYOND_WIDEST:
            raise ValueError(
                f"beyond_widest must be one of {', '.join(BEYOND_WIDEST)}, "
                f"not {self.beyond_widest!r}"
            )


class FunnelPoint(NamedTuple):
    """The front end's view of one error sample (SI; z1 and beta are dimensionless).

    Immutable (a named tuple: a controller makes one or more a step, and a tuple is several
    times cheaper to build than a frozen dataclass).

    Attributes:
        error_m: e1 = x1 - x_d.
        rho_m: rho(t) of the current plan.
        rho_rate_m_s: d rho / dt.
        beta: e1 / rho as the transform saw it (clamped or limited).
        transformed_error: z1 = S^-1(beta).
        transform_gain_1_m: varsigma = dz1/de1 in 1/m.
        upper_m, lower_m: the funnel edges kappa_upper rho and -kappa_lower rho.
        touched: e1 was on or outside the funnel.
    """

    error_m: float
    rho_m: float
    rho_rate_m_s: float
    beta: float
    transformed_error: float
    transform_gain_1_m: float
    upper_m: float
    lower_m: float
    touched: bool

    def velocity_feedback_m_s(self, k1: float) -> float:
        """e1 rho'/rho - k1 z1 / varsigma in m/s: alpha1 of eq. (37) without x_d'."""
        return (
            self.error_m * self.rho_rate_m_s / self.rho_m
            - k1 * self.transformed_error / self.transform_gain_1_m
        )

    @property
    def coupling_m(self) -> float:
        """rho^2 varsigma z1 in m (the unit-consistent V1 = rho^2 z1^2 / 2)."""
        return self.rho_m * self.rho_m * self.transform_gain_1_m * self.transformed_error


_new_tuple = tuple.__new__


class PpfFrontEnd:
    """e1 -> (rho, beta, z1, varsigma, coupling), touch and re-plan counting, re-planning.

    Args:
        performance: the designed funnel (rho_0, rho_inf, phi, kappas).
        settings: mode and re-plan thresholds.
        period_s: control period in s (for the saturation timer).

    Use per step: :meth:`update` (may re-plan, counts a touch) with the step's error, then
    :meth:`observe_command` with the unsaturated command. :meth:`evaluate` is pure for the
    current plan (controllers differentiate closed-form laws with it).

    Every formula is the one of :class:`~pneusus_hil.control.ppf.PerformanceFunction` with the
    plan's start and rho_start, written with constants read once here: the same operations on
    the same operands, so the same floats. An update evaluates exp(-phi (t - t_start)) once
    (twice after a re-plan) and derives rho, rho' and the re-plan test from it.
    """

    def __init__(
        self, performance: PerformanceFunction, settings: FunnelSettings, period_s: float
    ) -> None:
        self.performance = performance
        self.settings = settings
        self.period_s = period_s
        self.replanning = settings.mode == "replanning"
        self._rho_inf_m = performance.rho_inf_m
        self._negative_decay_rate_1_s = -performance.decay_rate_1_s
        self._kappa_upper = performance.kappa_upper
        self._kappa_lower = performance.kappa_lower
        self._negative_kappa_lower = -performance.kappa_lower
        fraction = settings.trigger_fraction
        # |e1| at the trigger, per unit rho, on each side; beta's limits in replanning mode.
        self._trigger_upper = fraction * performance.kappa_upper
        self._trigger_lower = fraction * performance.kappa_lower
        self._beta_low = -fraction * performance.kappa_lower
        self._saturation_trigger_s = settings.saturation_time_s - 1e-12
        widest_m = max(settings.maximum_rho_0_m, performance.rho_0_m)
        self.error_limits_m: tuple[float, float] | None = None
        """(lower, upper) e1 in m that the widest funnel holds at its trigger, in replanning
        mode with ``beyond_widest = "move_reference"`` (None otherwise): a controller with a
        moving reference keeps e1 inside by shifting the reference
        (:meth:`~pneusus_hil.control.reference.Reference.keep_error_within`)."""
        if self.replanning and settings.beyond_widest == "move_reference":
            self.error_limits_m = (-self._trigger_lower * widest_m, self._trigger_upper * widest_m)
        self._move_limit_periods = max(1, round(settings.move_reference_limit_s / period_s))
        self.reset()

    def reset(self) -> None:
        """Back to the designed funnel (t_start = 0, rho_start = rho_0); counts to zero."""
        self.plan_start_s = 0.0
        self.plan_rho_0_m = self.performance.rho_0_m
        self.funnel_touches = 0
        self.funnel_replans = 0
        self.saturated_against_s = 0.0
        self._fit_pending = False
        self._moved_periods = 0
        self._moves_exhausted = False

    def warm_start(self, last_t_s: float) -> None:
        """Bumpless start (module docstring): the plan continues from rho(``last_t_s``), the
        time in s of the controller's last step in its previous engagement, rebased to t = 0;
        the first :meth:`update` widens it around the present error if needed. Counts and
        the saturation timer restart at zero."""
        rho = self.rho_m(last_t_s) if math.isfinite(last_t_s) else self.performance.rho_0_m
        self.reset()
        self.plan_rho_0_m = max(rho, self.performance.rho_inf_m * (1.0 + 1e-9))
        self._fit_pending = True

    # --- a moving reference beyond the widest funnel ----------------------------------------
    def keep_reference_within(
        self, reference: Reference, body_height_m: float, sample: ReferenceSample
    ) -> ReferenceSample:
        """This step's reference ``sample``, moved if needed so that e1 = body_height_m -
        x_d (m) stays within :attr:`error_limits_m` (module docstring, "Beyond the widest
        funnel"); ``sample`` itself where nothing moves: in paper or ``touch`` mode, for a
        reference that cannot move, and after it moved for longer than
        ``move_reference_limit_s`` until e1 is back within 90 % of the limits by itself
        (checked in :meth:`update`). Call before :meth:`update`."""
        limits = self.error_limits_m
        if limits is None or self._moves_exhausted:
            return sample
        moved = reference.keep_error_within(body_height_m, sample, *limits)
        if moved is sample:
            self._moved_periods = 0
        else:
            self._moved_periods += 1
            if self._moved_periods > self._move_limit_periods:
                self._moves_exhausted = True
                self._moved_periods = 0
        return moved

    # --- the current plan ------------------------------------------------------------------
    def _decay(self, t_s: float) -> float:
        """exp(-phi (t - t_start)) of the current plan (-)."""
        return math.exp(self._negative_decay_rate_1_s * (t_s - self.plan_start_s))

    def _rho(self, decay: float) -> float:
        """rho in m of the current plan where exp(-phi (t - t_start)) is ``decay``."""
        return (self.plan_rho_0_m - self._rho_inf_m) * decay + self._rho_inf_m

    def rho_m(self, t_s: float) -> float:
        """rho(t) of the current plan in m."""
        return self._rho(self._decay(t_s))

    def rho_rate_m_s(self, t_s: float) -> float:
        """d rho / dt of the current plan in m/s."""
        return (
            self._negative_decay_rate_1_s
            * (self.plan_rho_0_m - self._rho_inf_m)
            * self._decay(t_s)
        )

    def evaluate(self, t_s: float, error_m: float) -> FunnelPoint:
        """The transform of ``error_m`` at ``t_s`` for the current plan (no state change)."""
        return self._point(error_m, self._decay(t_s))

    def _point(self, error_m: float, decay: float) -> FunnelPoint:
        """:meth:`evaluate` with the plan's exp(-phi (t - t_start)) already known (:meth:`_rho`
        written out, as rho' shares its first difference)."""
        span = self.plan_rho_0_m - self._rho_inf_m
        rho = span * decay + self._rho_inf_m
        upper, lower = self._kappa_upper * rho, self._negative_kappa_lower * rho
        beta = error_m / rho
        if self.replanning:
            touched = not lower < error_m < upper
            if beta < self._beta_low:  # min(max(beta, low), upper), without two calls
                beta = self._beta_low
            elif beta > self._trigger_upper:
                beta = self._trigger_upper
        else:
            beta, touched = self.performance.clamp_beta(beta)
        # PerformanceFunction.transform and .transform_gain, sharing their two differences.
        inside_lower, inside_upper = beta + self._kappa_lower, self._kappa_upper - beta
        # tuple.__new__ with the fields in order is FunnelPoint(...) without its Python-level
        # __new__ (half the cost; every funnel controller builds one or more a period).
        return _new_tuple(FunnelPoint, (
            error_m,
            rho,
            self._negative_decay_rate_1_s * span * decay,
            beta,
            0.5 * math.log(inside_lower / inside_upper),
            0.5 / rho * (1.0 / inside_lower + 1.0 / inside_upper),
            upper,
            lower,
            touched,
        ))

    # --- per-step state updates ------------------------------------------------------------
    def update(self, t_s: float, error_m: float) -> FunnelPoint:
        """Re-plan if needed (replanning mode; after a warm start the first update fits the
        plan around the error in either mode), then evaluate and count a touch."""
        decay = math.exp(self._negative_decay_rate_1_s * (t_s - self.plan_start_s))  # _decay
        if self._moves_exhausted:  # back within 90 % of the reach by itself: may move again
            lower_m, upper_m = self.error_limits_m  # type: ignore[misc]
            self._moves_exhausted = not REARM_FRACTION * lower_m <= error_m <= (
                REARM_FRACTION * upper_m)
        if self._fit_pending:
            self._fit_pending = False
            if self._at_edge(error_m, decay):
                self._widen(t_s, error_m, decay)
                decay = self._decay(t_s)
        elif self.replanning:
            # The re-plan test, _at_edge written out (the same operations): every period
            # of every funnel controller passes here.
            trigger = self._trigger_upper if error_m >= 0.0 else self._trigger_lower
            rho = (self.plan_rho_0_m - self._rho_inf_m) * decay + self._rho_inf_m
            if (abs(error_m) >= trigger * rho
                    or self.saturated_against_s >= self._saturation_trigger_s):
                self._widen(t_s, error_m, decay)
                self.funnel_replans += 1
                decay = self._decay(t_s)
        point = self._point(error_m, decay)
        self.funnel_touches += point.touched
        return point

    def observe_command(
        self,
        unsaturated_voltage_v: float,
        saturation_bound_v: float,
        error_m: float,
        error_rate_m_s: float,
    ) -> None:
        """Advance the saturation timer: saturated while |e1| grows (e1 e1' > 0)."""
        saturated = abs(unsaturated_voltage_v) >= saturation_bound_v
        if saturated and error_m * error_rate_m_s > 0.0:
            self.saturated_against_s += self.period_s
        else:
            self.saturated_against_s = 0.0

    def _at_edge(self, error_m: float, decay: float) -> bool:
        """|e1| at or beyond the trigger fraction of its side's bound (``decay`` as in
        :meth:`_point`)."""
        trigger = self._trigger_upper if error_m >= 0.0 else self._trigger_lower
        return abs(error_m) >= trigger * self._rho(decay)

    def _widen(self, t_s: float, error_m: float, decay: float) -> None:
        """A new plan from now with e1 at the restart fraction of its bound (never narrower
        than the current rho, never wider than the widest funnel)."""
        p = self.performance
        s = self.settings
        kappa = p.kappa_upper if error_m >= 0.0 else p.kappa_lower
        wanted = min(abs(error_m) / (s.restart_fraction * kappa), s.maximum_rho_0_m)
        self.plan_rho_0_m = max(wanted, self._rho(decay), p.rho_inf_m * (1.0 + 1e-9))
        self.plan_start_s = t_s
        self.saturated_against_s = 0.0
