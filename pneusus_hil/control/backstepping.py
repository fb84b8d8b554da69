"""Traditional backstepping and PPF backstepping on the nominal model (the paper's baselines).

Both follow the classic three-step design on x1' = x2, x2' = f2 + x5, x5' = f3 + g3 u with the
nominal model (no k_a, no p(t), nominal mass) and *exact* derivatives of the virtual controls,
which is what makes traditional backstepping "explode in complexity". Rather than expanding the
derivatives by hand, each virtual control is written once as a closed-form function of
(t, x) and its time derivative along the nominal dynamics is the directional derivative
d alpha/dt = d alpha/dt|_x + grad_x alpha . x', taken by one central difference of the
closed-form function (no measured signal is differentiated). The wheel acceleration x4' is
unknown to the controller (it needs the road) and taken as 0 in the feed-forward. The
reference x_d(t) (:mod:`pneusus_hil.control.reference`) enters through its exact derivatives:
within a step it is the cubic x_d + x_d' s + x_d'' s^2/2 + x_d''' s^3/6 in s = t - t_k, so the
feed-forwards contain x_d'' (in d alpha1/dt) and x_d''' (in d alpha2/dt).

* Traditional backstepping: alpha1 = x_d' - k1 e1 with e1 = x1 - x_d, coupling term e1
  (V1 = e1^2/2). (An earlier version formed x_d - k1 e1, adding metres to m/s; with the paper's
  x_d = 0 both agree.)
* PPF backstepping: alpha1 = x_d' + sat(e1 rho'/rho - k1 z1 / varsigma, limit) on the transformed
  error z1 of eq. (33) (the shared :class:`~pneusus_hil.control.funnel.PpfFrontEnd`), with the
  unit-consistent weight V1 = rho^2 z1^2 / 2 so the coupling term is rho^2 varsigma z1
  (CONTROL_NOTES change 2). The magnitude limit acts on the feedback part only, so the body
  may move with the reference. The funnel re-plans by default instead of breaking (a departure
  from the paper, see :mod:`pneusus_hil.control.funnel`; ``funnel.mode = "paper"`` restores it).

Bumpless start (``reset(initial_measurement, initial_command_v, command_rate_limit_v_s)``,
:mod:`pneusus_hil.control.base`): the laws are static in the state, so there is nothing to
align but the reference (restarted on the present wheel height, demand estimate kept), PPF's
funnel (its plan continued from the last step and widened around the present error,
:meth:`~pneusus_hil.control.funnel.PpfFrontEnd.warm_start`) and the command, which continues
from the voltage last applied (:class:`~pneusus_hil.control.base.CommandTransfer`).
"""

from __future__ import annotations

import math

from pneusus_hil.control.base import (
    DEFAULT_COMMAND_RATE_LIMIT_V_S,
    CommandTransfer,
    ControlOutput,
    GuardedStep,
    Measurement,
    PressureGuard,
    control_output,
    diverged_output,
    measured_states,
    restart_reference_and_command,
)
from pneusus_hil.control.funnel import FunnelPoint, PpfFrontEnd
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import ReferenceSample, make_reference
from pneusus_hil.control.saturation import saturate

_DERIVATIVE_STEP_S = 1e-5
_SIGNALS: tuple[str, ...] = (
    "tracking_error_m",
    "reference_height_m",
    "funnel_upper_m",
    "funnel_lower_m",
    "virtual_velocity_m_s",
    "virtual_x5_m_s2",
    "x5_m_s2",
    "unsaturated_voltage_v",
)


class Backstepping(GuardedStep):
    """Traditional backstepping with analytic virtual-control derivatives (nominal model)."""

    name = "backstepping"
    signal_names = _SIGNALS

    def __init__(self, parameters: ControllerParameters, period_s: float) -> None:
        self.parameters = parameters
        self.period_s = period_s
        # A paper law: the collapse floor without the recovery (PressureGuard says why).
        self.pressure_guard = PressureGuard(parameters.nominal, parameters.collapse_horizon_s)
        self.reference = make_reference(
            parameters.reference, parameters.desired_height_m, period_s
        )
        self._sample = ReferenceSample(parameters.desired_height_m)
        self._sample_time_s = 0.0
        # The step's memo of first_step (see _first_step_at): parallel lists, searched in
        # order; a handful of entries, cheaper than a dict keyed by float tuples.
        self._memo_t_s: list[float] = []
        self._memo_x1: list[float] = []
        self._memo_values: list[tuple[float, float]] = []
        self.transfer = CommandTransfer()

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """The reference restarts; the law itself is stateless. With a measurement: the
        bumpless start of the module docstring."""
        restart_reference_and_command(self.reference, self.transfer, initial_measurement,
                                      initial_command_v, command_rate_limit_v_s, self.period_s)
        self._sample = ReferenceSample(self.parameters.desired_height_m)
        self._sample_time_s = 0.0

    def reference_at(self, t_s: float) -> ReferenceSample:
        """x_d and its derivatives at ``t_s`` near the current step (exact cubic)."""
        return self._sample.at(t_s - self._sample_time_s)

    # The hooks a variant overrides ---------------------------------------------------------
    def first_step(self, t_s: float, x1: float) -> tuple[float, float]:
        """(alpha1, coupling) at (t, x1): the virtual velocity alpha1 = x_d' - k1 (x1 - x_d) in
        m/s and the dV1/dx1-shaped term that couples step 1 into alpha2 (here e1, in m)."""
        reference = self.reference_at(t_s)
        error_m = x1 - reference.height_m
        return reference.velocity_m_s - self.parameters.k1 * error_m, error_m

    def funnel_signals(self, t_s: float, x1: float) -> dict[str, float]:
        """e1 and the funnel edges the run is judged against (here the paper's, fixed)."""
        performance = self.parameters.performance
        rho = performance.rho_m(t_s)  # upper_m and lower_m of the performance function
        return {
            "tracking_error_m": x1 - self._sample.height_m,
            "reference_height_m": self._sample.height_m,
            "funnel_upper_m": performance.kappa_upper * rho,
            "funnel_lower_m": -performance.kappa_lower * rho,
        }

    def observe_command(self, voltage_v: float, x1: float, x2: float) -> None:
        """Called with the unsaturated command after each step (a funnel's saturation timer)."""

    # ---------------------------------------------------------------------------------------
    def _first_step_at(self, t_s: float, x1: float) -> tuple[float, float]:
        """:meth:`first_step`, evaluated once per distinct (t, x1) in a step (it is pure for
        the step's reference sample and funnel plan): the central differences revisit points
        (the centre of alpha2(t +- h) is a point of alpha1's difference at t), 10 evaluations
        a step of which 7 are distinct. The memo is emptied at the start of every step."""
        times, heights = self._memo_t_s, self._memo_x1
        for index in range(len(times)):
            if times[index] == t_s and heights[index] == x1:
                return self._memo_values[index]
        values = self.first_step(t_s, x1)
        self._remember(t_s, x1, values)
        return values

    def _remember(self, t_s: float, x1: float, values: tuple[float, float]) -> None:
        """Keep ``first_step(t_s, x1)`` for the rest of the step."""
        self._memo_t_s.append(t_s)
        self._memo_x1.append(x1)
        self._memo_values.append(values)

    def virtual_x5(self, t_s: float, x1: float, x2: float, x3: float, x4: float) -> float:
        """alpha2(t, x) in m/s^2: the x5 that makes e2' = -coupling - k2 e2."""
        p = self.parameters
        h = _DERIVATIVE_STEP_S
        alpha1, coupling = self._first_step_at(t_s, x1)
        alpha1_rate = (
            self._first_step_at(t_s + h, x1 + h * x2)[0]
            - self._first_step_at(t_s - h, x1 - h * x2)[0]
        ) / (2.0 * h)
        e2 = x2 - alpha1
        return -p.nominal.f2(x1, x2, x3, x4) + alpha1_rate - coupling - p.k2 * e2

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        p = self.parameters
        model = p.nominal
        x1, x2, x3, x4, x5 = measured_states(
            measurement, model.sprung_mass_kg, model.bellow_area_m2
        )
        self._sample = self.reference.step(t_s, x3, x4, x1, x2)
        self._sample_time_s = t_s
        self._memo_t_s.clear()
        self._memo_x1.clear()
        self._memo_values.clear()
        funnel = self.funnel_signals(t_s, x1)
        alpha1 = self._first_step_at(t_s, x1)[0]
        alpha2 = self.virtual_x5(t_s, x1, x2, x3, x4)
        h = _DERIVATIVE_STEP_S
        x2_rate = model.f2(x1, x2, x3, x4) + x5
        alpha2_rate = (
            self.virtual_x5(t_s + h, x1 + h * x2, x2 + h * x2_rate, x3 + h * x4, x4)
            - self.virtual_x5(t_s - h, x1 - h * x2, x2 - h * x2_rate, x3 - h * x4, x4)
        ) / (2.0 * h)
        e2 = x2 - alpha1
        e3 = x5 - alpha2
        voltage = (-model.f3(x1, x2, x3, x4, x5) + alpha2_rate - e2 - p.k3 * e3) / model.g3(x1, x3)
        if not math.isfinite(voltage):
            return diverged_output(self.signal_names)
        self.reference.observe_command(abs(voltage) >= p.saturation_bound_v)
        self.observe_command(voltage, x1, x2)
        return control_output(
            self.transfer.apply(self.pressure_guard.apply(
                saturate(voltage, p.saturation_bound_v), measurement
            )),
            {
                **funnel,
                "virtual_velocity_m_s": alpha1,
                "virtual_x5_m_s2": alpha2,
                "x5_m_s2": x5,
                "unsaturated_voltage_v": voltage,
            },
        )


class PpfBackstepping(Backstepping):
    """Backstepping on the PPF-transformed error (the paper's "PPF" baseline)."""

    name = "ppf"
    signal_names: tuple[str, ...] = (*_SIGNALS, "funnel_replans")

    def __init__(self, parameters: ControllerParameters, period_s: float) -> None:
        super().__init__(parameters, period_s)
        self.front_end = PpfFrontEnd(parameters.performance, parameters.funnel, period_s)

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Reference and funnel back to their designed start; counts to zero. With a
        measurement: the funnel continues from the last step's plan (module docstring)."""
        last_t_s = self._sample_time_s
        super().reset(initial_measurement, initial_command_v, command_rate_limit_v_s)
        if initial_measurement is None:
            self.front_end.reset()
        else:
            self.front_end.warm_start(last_t_s)

    @property
    def funnel_touches(self) -> int:  # type: ignore[override]
        """Samples with e1 on or outside the funnel since the last reset."""
        return self.front_end.funnel_touches

    @property
    def funnel_replans(self) -> int:  # type: ignore[override]
        """Re-plans of the funnel since the last reset."""
        return self.front_end.funnel_replans

    def first_step(self, t_s: float, x1: float) -> tuple[float, float]:
        """alpha1 = x_d' + sat(e1 rho'/rho - k1 z1 / varsigma, limit) in m/s and the coupling
        rho^2 varsigma z1 in m (the unit-consistent weight V1 = rho^2 z1^2 / 2), from one
        evaluation of the funnel."""
        reference = self.reference_at(t_s)
        return self._first_step(reference, self.front_end.evaluate(t_s, x1 - reference.height_m))

    def _first_step(self, reference: ReferenceSample, point: FunnelPoint) -> tuple[float, float]:
        p = self.parameters
        feedback = point.velocity_feedback_m_s(p.k1)
        alpha1 = reference.velocity_m_s + saturate(feedback, p.velocity_command_limit_m_s)
        return alpha1, point.coupling_m

    def funnel_signals(self, t_s: float, x1: float) -> dict[str, float]:
        """Re-plans the funnel if needed, counts a touch and reports the funnel it used.

        The update's point is the first step's at (t, x1) (the reference sample itself, the
        plan as updated), so it also fills that entry of the step's memo. A moving reference
        is first kept within the widest funnel's reach
        (:meth:`PpfFrontEnd.keep_reference_within`)."""
        self._sample = self.front_end.keep_reference_within(self.reference, x1, self._sample)
        point = self.front_end.update(t_s, x1 - self._sample.height_m)
        self._remember(t_s, x1, self._first_step(self._sample, point))
        return {
            "tracking_error_m": point.error_m,
            "reference_height_m": self._sample.height_m,
            "funnel_upper_m": point.upper_m,
            "funnel_lower_m": point.lower_m,
            "funnel_replans": float(self.front_end.funnel_replans),
        }

    def observe_command(self, voltage_v: float, x1: float, x2: float) -> None:
        """The funnel's saturation timer: saturated while |e1| grows."""
        sample = self._sample
        self.front_end.observe_command(
            voltage_v,
            self.parameters.saturation_bound_v,
            x1 - sample.height_m,
            x2 - sample.velocity_m_s,
        )
