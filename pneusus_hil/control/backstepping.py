"""Traditional backstepping and PPF backstepping on the nominal model (the paper's baselines).

Both follow the classic three-step design on x1' = x2, x2' = f2 + x5, x5' = f3 + g3 u with the
nominal model (no k_a, no p(t), nominal mass) and *exact* derivatives of the virtual controls,
which is what makes traditional backstepping "explode in complexity". Rather than expanding the
derivatives by hand, each virtual control is written once as a closed-form function of
(t, x) and its time derivative along the nominal dynamics is the directional derivative
d alpha/dt = d alpha/dt|_x + grad_x alpha . x', taken by one central difference of the
closed-form function (no measured signal is differentiated). The wheel acceleration x4' is
unknown to the controller (it needs the road) and taken as 0 in the feed-forward.

* Traditional backstepping: alpha1 = x_d - k1 e1, coupling term e1 (V1 = e1^2/2).
* PPF backstepping: alpha1 = e1 rho'/rho - k1 z1 / varsigma on the transformed error z1 of
  eq. (33), limited to |alpha1| <= velocity_command_limit_m_s, with the unit-consistent weight
  V1 = rho^2 z1^2 / 2 so the coupling term is rho^2 varsigma z1 (CONTROL_NOTES change 2).
"""

from __future__ import annotations

import math

from pneusus_hil.control.base import (
    ControlOutput,
    GuardedStep,
    Measurement,
    diverged_output,
    measured_states,
)
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.saturation import saturate

_DERIVATIVE_STEP_S = 1e-5
_SIGNALS = (
    "tracking_error_m",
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
        self.funnel_touches = 0

    def reset(self) -> None:
        """Stateless apart from the funnel-touch count."""
        self.funnel_touches = 0

    # The two hooks a variant overrides -----------------------------------------------------
    def virtual_velocity(self, t_s: float, x1: float) -> float:
        """alpha1(t, x1) in m/s."""
        p = self.parameters
        return p.desired_height_m - p.k1 * (x1 - p.desired_height_m)

    def coupling(self, t_s: float, x1: float) -> float:
        """dV1/dx1-shaped term that couples step 1 into alpha2 (here e1, in m)."""
        return x1 - self.parameters.desired_height_m

    # ---------------------------------------------------------------------------------------
    def virtual_x5(self, t_s: float, x1: float, x2: float, x3: float, x4: float) -> float:
        """alpha2(t, x) in m/s^2: the x5 that makes e2' = -coupling - k2 e2."""
        p = self.parameters
        h = _DERIVATIVE_STEP_S
        alpha1 = self.virtual_velocity(t_s, x1)
        alpha1_rate = (
            self.virtual_velocity(t_s + h, x1 + h * x2)
            - self.virtual_velocity(t_s - h, x1 - h * x2)
        ) / (2.0 * h)
        e2 = x2 - alpha1
        return -p.nominal.f2(x1, x2, x3, x4) + alpha1_rate - self.coupling(t_s, x1) - p.k2 * e2

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        p = self.parameters
        model = p.nominal
        x1, x2, x3, x4, x5 = measured_states(
            measurement, model.sprung_mass_kg, model.bellow_area_m2
        )
        alpha1 = self.virtual_velocity(t_s, x1)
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
            return diverged_output(_SIGNALS)
        performance = p.performance
        return ControlOutput(
            saturate(voltage, p.saturation_bound_v),
            {
                "tracking_error_m": x1 - p.desired_height_m,
                "funnel_upper_m": performance.upper_m(t_s),
                "funnel_lower_m": performance.lower_m(t_s),
                "virtual_velocity_m_s": alpha1,
                "virtual_x5_m_s2": alpha2,
                "x5_m_s2": x5,
                "unsaturated_voltage_v": voltage,
            },
        )


class PpfBackstepping(Backstepping):
    """Backstepping on the PPF-transformed error (the paper's "PPF" baseline)."""

    name = "ppf"

    def _transformed(self, t_s: float, x1: float) -> tuple[float, float, float, float]:
        """(e1, rho, z1, varsigma) with beta clamped just inside the funnel."""
        performance = self.parameters.performance
        error_m = x1 - self.parameters.desired_height_m
        rho_m = performance.rho_m(t_s)
        beta, _ = performance.clamp_beta(error_m / rho_m)
        return error_m, rho_m, performance.transform(beta), performance.transform_gain(beta, rho_m)

    def virtual_velocity(self, t_s: float, x1: float) -> float:
        """alpha1 = e1 rho'/rho - k1 z1 / varsigma, limited in magnitude (m/s)."""
        p = self.parameters
        error_m, rho_m, z1, gain = self._transformed(t_s, x1)
        alpha1 = error_m * p.performance.rho_rate_m_s(t_s) / rho_m - p.k1 * z1 / gain
        return saturate(alpha1, p.velocity_command_limit_m_s)

    def coupling(self, t_s: float, x1: float) -> float:
        """rho^2 varsigma z1 in m (the unit-consistent weight V1 = rho^2 z1^2 / 2)."""
        _, rho_m, z1, gain = self._transformed(t_s, x1)
        return rho_m * rho_m * gain * z1

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        """One control period; counts the samples where e1 touched the funnel."""
        performance = self.parameters.performance
        error_m = measurement.body_height_m - self.parameters.desired_height_m
        _, touched = performance.clamp_beta(error_m / performance.rho_m(t_s))
        self.funnel_touches += touched
        return super().step(t_s, measurement)
