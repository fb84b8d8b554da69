"""The paper's adaptive neural command-filtered backstepping with PPF, Nussbaum gain and
input saturation (Section III), in a working discrete-time form and a paper-literal form.

Design, step by step (t is the time since engagement)::

    e1 = x1 - x_d, beta = e1 / rho, z1 = S^-1(beta), varsigma = dz1/de1       (eqs. 27-34)
    alpha1 = x_d' + e1 rho'/rho - k1 z1 / varsigma                            (eq. 37)
    x2c = x_d' + L, x2c' = x_d'' + L', L, L' = Levant(sat(alpha1 - x_d', limit))
    e2 = x2 - x2c, z2 = e2 - omega2                                           (eqs. 39-40)
    alpha2 = -c z1 - z2 S2'S2 theta / (2 r2^2) + x2c' - z2 - k2 e2            (eq. 46)
    x3c, x3c' = Levant(alpha2), z3 = e3 = x5 - x3c                            (eqs. 52-54)
    w = k3 z3 + z3 S3'S3 theta / (2 r3^2) [+ z2 - x3c']                       (eq. 61)
    u = sat(N(zeta) w),  zeta' = gain z3 w                                    (eqs. 12, 61, 62)
    omega2' = -k2 omega2 + (x3c - alpha2)                                     (eq. 41)
    theta' = m/(2 r2^2) z2^2 S2'S2 + m/(2 r3^2) z3^2 S3'S3 - q theta          (eq. 67)

The RBF inputs are X2 = [x1, x2] and X3 = [x1, x2, x5].

Default variant (each change from CONTROL_NOTES, each needed in discrete time):

1. implicit (backward-Euler) Levant steps;
2. unit-consistent V1 = rho^2 z1^2 / 2, so the coupling term is c = rho^2 varsigma z1 instead
   of the paper's varsigma z1;
3. |x2c| <= velocity_command_limit_m_s;
4. the known terms z2 and x3c' are kept outside the network in w (bracketed above);
5. theta projected onto [0, theta_max], theta_max = min(2 r2^2 k2 / max S2'S2,
   2 r3^2 k3 / max S3'S3), keeping the NN damping gains below the sampled loop's limit;
6. zeta(0) = 2.0 (inside the stabilising lobe N < 0 for g3 > 0) and a small zeta gain. This
   keeps the Nussbaum gain where the sampled loop is stable, and so limits the
   unknown-control-direction feature: a plant with g3 < 0 would need zeta to travel to the next
   lobe, which the small gain makes slow. A scaled Nussbaum function is an open improvement.

Two further departures shared by every funnel controller: the PPF front end
(:class:`~pneusus_hil.control.funnel.PpfFrontEnd`) re-plans the funnel instead of letting it
break (``funnel.mode = "replanning"``, the default; it never triggers on the paper scenario),
and x_d(t) may move (:mod:`pneusus_hil.control.reference`): its exact derivatives x_d', x_d''
bypass the first command filter, which only shapes the feedback part of alpha1. With the
paper's x_d = 0 both are exactly the paper's design.

Bumpless start (``reset(initial_measurement, initial_command_v, command_rate_limit_v_s)``, the
daemon's engagements; :mod:`pneusus_hil.control.base`): the Levant filters restart on the
present virtual controls with zero derivatives (their first step passes the input through),
omega2 restarts at 0 (consistent with filters that sit on their inputs), the funnel continues
the plan it had at the last step and widens around the present error if needed
(:meth:`~pneusus_hil.control.funnel.PpfFrontEnd.warm_start`), theta and zeta are kept while
they are finite (and theta within [0, theta_max] where it is projected), the reference restarts
as after a reset (``proposed_road``'s on the body's height and velocity, its ``start``) with its
demand estimate kept, and the command continues from the
voltage last applied (:class:`~pneusus_hil.control.base.CommandTransfer`). Before the first
step all of this is the initial state, so a first engagement on the scenario's initial state
is ``reset()``.

``model_velocity_error_rate`` (``proposed_road``'s variant): the x5 command filter takes alpha2
without its -k2 e2 term, and that term's rate -k2 (x2' - x2c') takes x2' = x5 + f2 from the
design model (eq. 18) instead of the filter's derivative of the measured body velocity::

    x3c = Levant(alpha2 + k2 e2) - k2 e2,  x3c' = Levant'(alpha2 + k2 e2) - k2 (x5 + f2 - x2c')

In the daemon x2 is an estimate: differentiating it fed the estimate's error, largest at
5-10 Hz, into the command with a gain that grows with frequency (about N k2 2 pi f). The model
term misses what the design model does not know (k_a, the load, d(t)), which the adaptive terms
and the feedback carry as for every other term (:mod:`pneusus_hil.control.proposed_road`, item
8, for what it measured).

``feed_forward_guard`` (``proposed_road``'s variant; ``[controller.proposed_road]
feed_forward_guard_rho_inf``, default 2, 0 = off): beyond that many rho_inf from its reference
and moving away from it, the known terms z2 - x3c' may cancel the x5 feedback k3 z3 but not
reverse it, except where that feedback pushes the suspension further towards a stop than
``feed_forward_guard_travel_m`` (:func:`guarded_known_terms`;
:mod:`pneusus_hil.control.proposed_road`, item 13).

``saturation_compensation`` (``proposed_road``'s variant; ``[controller.proposed_road]
saturation_compensation``, default ``"auxiliary"``): an auxiliary system for the input
saturation (the compensating-signal idea of the command filters, carried to the valve), in
x5's units::

    xi3' = -c3 xi3 + g3 sat(u_applied - N(zeta) w, du_max),    z3 = x5 - x3c - xi3,
    omega2' = -k2 omega2 + (x3c - alpha2) + xi3

with g3 the design model's input gain (eq. 18), c3 = ``saturation_compensation_decay_rate_1_s``
(default 9 1/s, three times k3) and du_max = ``saturation_compensation_excess_limit_v``
(default 20 V, twice the valve's bound: a law that asks 20 times the bound, as on a physical
table-top hump, does not leave an error 20 times what the bound alone left). xi3 is the part of
the x5 error that the valve's bound (and the guards after it) caused rather than the law:
without it, a command the valve cannot give keeps its whole error in z3 and in omega2, and
the law goes on asking for it after the event that needed it is over. The paper's eq. 61 has
no such term (its saturation enters only through sat(.)); this is a departure, measured in
:mod:`pneusus_hil.control.proposed_road` (item 17). Off (``"off"``), xi3 stays 0 and every
float is the law's without it.

``deflection_balance`` (``proposed_road``'s variant; ``[controller]
deflection_balance_time_constant_s``, default 1 s, 0 = off): the ride-height balance of
:mod:`pneusus_hil.control.balance` scales down the command that would move the suspension's
mean deflection further from ``desired_height_m`` once it is more than 1 cm off (fills only
with the bellow above its static pressure), before the pressure guard.

The ``paper_literal`` variant drops all six changes (forward-Euler filters, R1 = 40, zeta(0) =
0, gain 1, no limits) and uses the paper's funnel: it diverges, and the divergence is reported,
not raised.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mypy_extensions import mypyc_attr

from pneusus_hil.control.balance import DeflectionBalance, deflection_balance
from pneusus_hil.control.base import (
    DEFAULT_COMMAND_RATE_LIMIT_V_S,
    CommandTransfer,
    ControlOutput,
    GuardedStep,
    Measurement,
    PressureGuard,
    adaptive_value_or,
    control_output,
    diverged_output,
    measured_states,
)
from pneusus_hil.control.funnel import PpfFrontEnd
from pneusus_hil.control.levant import LevantDifferentiator
from pneusus_hil.control.nussbaum import nussbaum_gain
from pneusus_hil.control.parameters import (
    SATURATION_COMPENSATION_DECAY_RATE_1_S,
    SATURATION_COMPENSATION_EXCESS_LIMIT_V,
    ControllerParameters,
)
from pneusus_hil.control.rbf import GaussianLayer, NestedEnergies
from pneusus_hil.control.reference import make_reference
from pneusus_hil.control.saturation import saturate

#: Operating box of the RBF inputs: x1 in m, x2 in m/s, x5 in m/s^2 (CONTROL_NOTES).
RBF_BOX_LOW = (-0.06, -0.6, -15.0)
RBF_BOX_HIGH = (0.06, 0.6, 15.0)

_SIGNALS: tuple[str, ...] = (
    "tracking_error_m",
    "reference_height_m",
    "funnel_upper_m",
    "funnel_lower_m",
    "funnel_replans",
    "transformed_error",
    "velocity_command_m_s",
    "x5_command_m_s2",
    "compensation_2_m_s",
    "theta",
    "nussbaum_zeta",
    "nussbaum_gain",
    "x5_m_s2",
    "unsaturated_voltage_v",
    "funnel_touched",
)


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class ProposedVariant:
    """Switches between the working discrete-time design and the literal transcription."""

    name: str = "proposed"
    implicit_filters: bool = True
    weighted_first_step: bool = True
    limit_velocity_command: bool = True
    known_terms_outside_network: bool = True
    project_theta: bool = True
    model_velocity_error_rate: bool = False
    levant_r1: float | None = None
    zeta_initial: float | None = None
    zeta_gain: float | None = None
    funnel_mode: str | None = None
    collapse_recovery: bool = False
    feed_forward_guard: bool = False
    deflection_balance: bool = False
    saturation_compensation: bool = False
    saturation_compensation_decay_rate_1_s: float = SATURATION_COMPENSATION_DECAY_RATE_1_S
    saturation_compensation_excess_limit_v: float = SATURATION_COMPENSATION_EXCESS_LIMIT_V


#: The body's speed relative to its reference (m/s) from which the feed-forward guard acts fully.
FEED_FORWARD_GUARD_SPEED_M_S = 0.05
#: The suspension travel (m) over which the feed-forward guard gives way near a stop.
FEED_FORWARD_GUARD_TRAVEL_WIDTH_M = 0.01


def guarded_known_terms(
    known: float,
    feedback: float,
    error_m: float,
    relative_velocity_m_s: float,
    start_m: float,
    width_m: float,
    deflection_m: float = 0.0,
    travel_m: float = math.inf,
) -> float:
    """The known terms z2 - x3c' of w (``known``, in w's units) under the feed-forward guard.

    While the body is more than ``start_m`` (m) from its reference and moving away from it
    (``error_m`` e1 and ``relative_velocity_m_s`` x2 - x_d' of one sign), the known terms may
    cancel the x5 feedback ``feedback`` = k3 z3 but not reverse it; the share of that limit
    grows linearly to 1 over ``width_m`` (m) further out and up to a relative speed of
    :data:`FEED_FORWARD_GUARD_SPEED_M_S`, so the law stays continuous. Elsewhere ``known``
    is returned unchanged.

    The guard gives way near an end stop: where the feedback pushes the suspension towards a
    stop (a body below its reference is lifted, extending it; one above is lowered,
    compressing it) and the suspension deflection ``deflection_m`` = x1 - x3 (m, extension
    positive) is already more than ``travel_m`` (m) that way, the share falls linearly to 0
    over :data:`FEED_FORWARD_GUARD_TRAVEL_WIDTH_M` further. There the body moves with the
    wheel whatever the bellow does, and holding the feedback's direction only loads the stop.
    """
    excess_m = abs(error_m) - start_m
    if excess_m <= 0.0 or error_m * relative_velocity_m_s <= 0.0 or feedback == 0.0:
        return known
    towards_stop_m = -deflection_m if error_m > 0.0 else deflection_m
    stop_share = 1.0 - (towards_stop_m - travel_m) / FEED_FORWARD_GUARD_TRAVEL_WIDTH_M
    if stop_share <= 0.0:
        return known
    limit = -feedback
    clamped = max(known, limit) if feedback > 0.0 else min(known, limit)
    share = min(excess_m / width_m, 1.0) * min(
        abs(relative_velocity_m_s) / FEED_FORWARD_GUARD_SPEED_M_S, 1.0) * min(stop_share, 1.0)
    if share >= 1.0:
        return clamped
    return known + share * (clamped - known)


DEFAULT_VARIANT = ProposedVariant()
PAPER_LITERAL_VARIANT = ProposedVariant(
    name="proposed_paper_literal",
    implicit_filters=False,
    weighted_first_step=False,
    limit_velocity_command=False,
    known_terms_outside_network=False,
    project_theta=False,
    levant_r1=40.0,
    zeta_initial=0.0,
    zeta_gain=1.0,
    funnel_mode="paper",
)


class ProposedController(GuardedStep):
    """Adaptive neural command-filtered backstepping with PPF, Nussbaum gain and saturation."""

    signal_names = _SIGNALS

    def __init__(
        self,
        parameters: ControllerParameters,
        period_s: float,
        variant: ProposedVariant = DEFAULT_VARIANT,
    ) -> None:
        self.parameters = parameters
        self.period_s = period_s
        self.pressure_guard = PressureGuard(
            parameters.nominal, parameters.collapse_horizon_s,
            parameters.saturation_bound_v if variant.collapse_recovery else None,
        )
        self.variant = variant
        self.name = variant.name
        r1 = variant.levant_r1 if variant.levant_r1 is not None else parameters.levant_r1
        implicit = variant.implicit_filters
        self.velocity_filter = LevantDifferentiator(r1, parameters.levant_r2, period_s, implicit)
        self.x5_filter = LevantDifferentiator(r1, parameters.levant_r2, period_s, implicit)
        self.reference = make_reference(
            parameters.reference, parameters.desired_height_m, period_s
        )
        funnel = parameters.funnel
        if variant.funnel_mode is not None:
            funnel = dataclasses.replace(funnel, mode=variant.funnel_mode)
        self.front_end = PpfFrontEnd(parameters.performance, funnel, period_s)
        count, width = parameters.node_count, parameters.rbf_width_fraction
        self.network_2 = GaussianLayer(RBF_BOX_LOW[:2], RBF_BOX_HIGH[:2], count, width)
        self.network_3 = GaussianLayer(RBF_BOX_LOW, RBF_BOX_HIGH, count, width)
        # X3 extends X2 by x5, so one pass over the nodes gives both S'S (the same floats).
        self.networks = NestedEnergies(self.network_2, self.network_3)
        self.theta_max = min(
            2.0 * parameters.r2**2 * parameters.k2 / self.network_2.maximum_energy,
            2.0 * parameters.r3**2 * parameters.k3 / self.network_3.maximum_energy,
        )
        self.zeta_initial = (
            variant.zeta_initial
            if variant.zeta_initial is not None
            else parameters.nussbaum_zeta_initial
        )
        self.zeta_gain = (
            variant.zeta_gain
            if variant.zeta_gain is not None
            else parameters.nussbaum_adaptation_gain
        )
        # Constants of the step's expressions, formed once (the same floats as in place).
        self._nominal = parameters.nominal
        self._rebound_guard_m = parameters.nominal.rebound_guard_m
        guard_widths = (parameters.proposed_road.feed_forward_guard_rho_inf
                        if variant.feed_forward_guard else 0.0)
        self._guard_width_m = parameters.performance.rho_inf_m
        self._guard_start_m = guard_widths * self._guard_width_m
        self._guard_travel_m = parameters.proposed_road.feed_forward_guard_travel_m
        self._mass_kg = parameters.nominal.sprung_mass_kg
        self._area_m2 = parameters.nominal.bellow_area_m2
        self._two_r2_squared = 2.0 * parameters.r2**2
        self._two_r3_squared = 2.0 * parameters.r3**2
        self._theta_gain_2 = parameters.adaptation_gain / (2.0 * parameters.r2**2)
        self._theta_gain_3 = parameters.adaptation_gain / (2.0 * parameters.r3**2)
        self._saturation_compensation = variant.saturation_compensation
        if variant.saturation_compensation:
            self.signal_names = (*_SIGNALS, "compensation_3_m_s2")
        self._compensation_3_decay_rate_1_s = variant.saturation_compensation_decay_rate_1_s
        self._compensation_3_excess_limit_v = variant.saturation_compensation_excess_limit_v
        self.balance = (deflection_balance(parameters, period_s) if variant.deflection_balance
                        else DeflectionBalance.off(period_s))
        self.transfer = CommandTransfer()
        self._last_t_s: float = 0.0
        """Time in s of the last step (a warm start continues the funnel's plan from it)."""
        self.theta = 0.0
        self.zeta = self.zeta_initial
        self.reset()

    @property
    def funnel_touches(self) -> int:  # type: ignore[override]
        """Samples with e1 on or outside the funnel since the last reset."""
        return self.front_end.funnel_touches

    @property
    def funnel_replans(self) -> int:  # type: ignore[override]
        """Re-plans of the funnel since the last reset."""
        return self.front_end.funnel_replans

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Without a measurement: back to the initial state (filters, reference and funnel,
        omega2 = 0, theta = 0, zeta = zeta(0)). With one: a bumpless start (module docstring);
        the measurement itself reaches the controller with the first step."""
        self.velocity_filter.reset()
        self.x5_filter.reset()
        self.compensation_2_m_s = 0.0
        self.compensation_3_m_s2 = 0.0
        if initial_measurement is None:
            self.balance.reset()
            self.reference.reset()
            self.front_end.reset()
            self.theta = 0.0
            self.zeta = self.zeta_initial
            self.transfer.stop()
        else:
            self.reference.warm_reset()
            self.front_end.warm_start(self._last_t_s)
            high = self.theta_max if self.variant.project_theta else math.inf
            self.theta = adaptive_value_or(self.theta, 0.0, 0.0, high)
            self.zeta = adaptive_value_or(self.zeta, self.zeta_initial)
            self.transfer.start(initial_command_v, command_rate_limit_v_s, self.period_s)
        self._last_t_s = 0.0

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        p = self.parameters
        v = self.variant
        dt = self.period_s
        self._last_t_s = t_s
        x1, x2, x3, x4, x5 = measured_states(measurement, self._mass_kg, self._area_m2)
        energy_2, energy_3 = self.networks.energies(x1, x2, x5)  # S2'S2 at X2, S3'S3 at X3

        # Step 1-2: reference, PPF transform (the shared front end) and the virtual velocity.
        reference = self.front_end.keep_reference_within(
            self.reference, x1, self.reference.step(t_s, x3, x4, x1, x2))
        point = self.front_end.update(t_s, x1 - reference.height_m)
        e1, z1 = point.error_m, point.transformed_error
        feedback = point.velocity_feedback_m_s(p.k1)
        limit = p.velocity_command_limit_m_s
        if v.limit_velocity_command and not -limit <= feedback <= limit:
            feedback = saturate(feedback, limit)
        filtered, filtered_rate = self.velocity_filter.step(feedback)
        x2c = reference.velocity_m_s + filtered
        x2c_rate = reference.acceleration_m_s2 + filtered_rate

        # Step 3: virtual x5 with the first network's damping term.
        e2 = x2 - x2c
        compensation_2 = self.compensation_2_m_s
        z2 = e2 - compensation_2
        coupling = point.coupling_m if v.weighted_first_step else point.transform_gain_1_m * z1
        theta = self.theta
        damping_2 = z2 * energy_2 * theta / self._two_r2_squared
        alpha2 = -coupling - damping_2 + x2c_rate - z2 - p.k2 * e2
        if v.model_velocity_error_rate:
            # The command filter takes alpha2 without -k2 e2, whose rate comes from the
            # design model (eq. 18: x2' = x5 + f2) instead of the filter's derivative of the
            # measured (in the daemon: estimated) body velocity (module docstring).
            filtered_rest, rest_rate = self.x5_filter.step(alpha2 + p.k2 * e2)
            body_acceleration = x5 + self._nominal.f2(x1, x2, x3, x4)
            x3c = filtered_rest - p.k2 * e2
            x3c_rate = rest_rate - p.k2 * (body_acceleration - x2c_rate)
        else:
            x3c, x3c_rate = self.x5_filter.step(alpha2)

        # Step 4: actual input through the Nussbaum gain and the saturation.
        compensation_3 = self.compensation_3_m_s2  # xi3: 0 unless saturation_compensation
        z3 = x5 - x3c - compensation_3
        w = p.k3 * z3 + z3 * energy_3 * theta / self._two_r3_squared
        if v.known_terms_outside_network:
            known = z2 - x3c_rate
            if self._guard_start_m > 0.0:
                known = guarded_known_terms(known, p.k3 * z3, e1, x2 - reference.velocity_m_s,
                                            self._guard_start_m, self._guard_width_m,
                                            x1 - x3, self._guard_travel_m)
            w += known
        zeta = self.zeta
        nussbaum = nussbaum_gain(zeta)
        unsaturated = nussbaum * w
        bound = p.saturation_bound_v
        voltage = unsaturated if -bound <= unsaturated <= bound else saturate(unsaturated, bound)
        if self.balance.enabled:  # proposed_road's ride-height balance, before the guards
            voltage = self.balance.apply(voltage, x1 - x3, measurement.bellow_pressure_pa)
        voltage = self.pressure_guard.apply(voltage, measurement)  # the last word: recovery
        if voltage > 0.0 and x1 - x3 > self._rebound_guard_m and x2 > x4:
            voltage = 0.0  # no filling into the rebound stop (proposed_road's option)
        if self.transfer.active:  # a bumpless start's transfer (CommandTransfer.apply)
            voltage = self.transfer.apply(voltage)

        # Adaptation (forward Euler), evaluated with this step's errors.
        signals = {
            "tracking_error_m": e1,
            "reference_height_m": reference.height_m,
            "funnel_upper_m": point.upper_m,
            "funnel_lower_m": point.lower_m,
            "funnel_replans": float(self.front_end.funnel_replans),
            "transformed_error": z1,
            "velocity_command_m_s": x2c,
            "x5_command_m_s2": x3c,
            "compensation_2_m_s": compensation_2,
            "theta": theta,
            "nussbaum_zeta": zeta,
            "nussbaum_gain": nussbaum,
            "x5_m_s2": x5,
            "unsaturated_voltage_v": unsaturated,
            "funnel_touched": float(point.touched),
        }
        self.front_end.observe_command(unsaturated, bound, e1, x2 - reference.velocity_m_s)
        self.reference.observe_command(abs(unsaturated) >= bound)
        compensation_2 += dt * (-p.k2 * compensation_2 + (x3c - alpha2) + compensation_3)
        self.compensation_2_m_s = compensation_2
        if self._saturation_compensation:  # what the bound and the guards took from the law
            signals["compensation_3_m_s2"] = compensation_3  # the value this step used
            excess_v = voltage - unsaturated
            limit_v = self._compensation_3_excess_limit_v
            if not -limit_v <= excess_v <= limit_v:
                excess_v = saturate(excess_v, limit_v)
            compensation_3 += dt * (
                -self._compensation_3_decay_rate_1_s * compensation_3
                + self._nominal.g3(x1, x3) * excess_v)
            self.compensation_3_m_s2 = compensation_3
        theta_rate = (
            self._theta_gain_2 * z2 * z2 * energy_2
            + self._theta_gain_3 * z3 * z3 * energy_3
            - p.leakage * theta
        )
        theta += dt * theta_rate
        if v.project_theta:  # onto [0, theta_max]
            if theta < 0.0:
                theta = 0.0
            elif theta > self.theta_max:
                theta = self.theta_max
        self.theta = theta
        zeta += dt * self.zeta_gain * z3 * w
        self.zeta = zeta
        isfinite = math.isfinite
        if not (
            isfinite(unsaturated) and isfinite(theta) and isfinite(zeta)
            and isfinite(compensation_2) and isfinite(compensation_3)
        ):
            return diverged_output(self.signal_names)
        return control_output(voltage, signals)
