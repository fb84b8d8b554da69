"""Command-filtered backstepping (Farrell et al.) with compensating signals: the "CFC" baseline.

Nominal model, Levant command filters (the same as the proposed controller's) and the
compensating signals of eq. (25)::

    alpha1 = x_d' - k1 e1                     x2c = x_d' + L, x2c' = x_d'' + L'
                                              with L, L' = filter(sat(-k1 e1, limit))
    alpha2 = -f2 - k2 e2 + x2c' - z1          x3c, x3c' = filter(alpha2)
    u      = sat((-f3 - k3 e3 + x3c' - z2) / g3)
    omega1' = -k1 omega1 + omega2 + (x2c - alpha1)
    omega2' = -k2 omega2 - omega1 + (x3c - alpha2)

with e1 = x1 - x_d, e2 = x2 - x2c, e3 = x5 - x3c and z_i = e_i - omega_i. The reference's own
derivatives x_d', x_d'' are exact (:mod:`pneusus_hil.control.reference`) and bypass the first
filter, which only shapes the feedback part; with the paper's constant x_d both forms agree
(an earlier docstring wrote alpha1 = x_d - k1 e1, which adds metres to m/s). The compensating
signals also absorb the magnitude limit on the feedback part of x2c (CONTROL_NOTES change 3).
Forward Euler on omega.

Bumpless start (``reset(initial_measurement, initial_command_v, command_rate_limit_v_s)``,
:mod:`pneusus_hil.control.base`): both filters restart on their present inputs with zero
derivatives, as after a plain reset (keeping the derivatives they had, ``warm_reset``, made the
first command jump: on a forced SAFE scan of the paper scenario its step from the applied
voltage reached the gate's 10 V at 5 of 22 phases, against at most 8.4 V now, for the same e1),
the compensating signals restart at zero (a filter on its input has no lag to compensate, and a
non-zero omega would shift the compensated errors z1, z2 and with them the body for as long as
it takes to decay), the reference restarts as after a reset (on the present wheel height, or
with ``start = "body"`` on the body's height and velocity) with its demand estimate kept,
and the command continues from the voltage last applied
(:class:`~pneusus_hil.control.base.CommandTransfer`).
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
from pneusus_hil.control.levant import LevantDifferentiator
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import make_reference
from pneusus_hil.control.saturation import saturate

_SIGNALS: tuple[str, ...] = (
    "tracking_error_m",
    "reference_height_m",
    "funnel_upper_m",
    "funnel_lower_m",
    "velocity_command_m_s",
    "x5_command_m_s2",
    "compensation_1_m",
    "compensation_2_m_s",
    "x5_m_s2",
    "unsaturated_voltage_v",
)


class CommandFilteredController(GuardedStep):
    """Farrell's command-filtered backstepping on the nominal model."""

    name = "cfc"
    signal_names = _SIGNALS

    def __init__(self, parameters: ControllerParameters, period_s: float) -> None:
        self.parameters = parameters
        self.period_s = period_s
        # A paper law: the collapse floor without the recovery (PressureGuard says why).
        self.pressure_guard = PressureGuard(parameters.nominal, parameters.collapse_horizon_s)
        self.velocity_filter = LevantDifferentiator(
            parameters.levant_r1, parameters.levant_r2, period_s
        )
        self.x5_filter = LevantDifferentiator(parameters.levant_r1, parameters.levant_r2, period_s)
        self.reference = make_reference(
            parameters.reference, parameters.desired_height_m, period_s
        )
        self.compensation_1_m = 0.0
        self.compensation_2_m_s = 0.0
        self.transfer = CommandTransfer()

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Filters and reference restart on their next input; compensating signals to zero.
        With a measurement: the bumpless start of the module docstring."""
        self.velocity_filter.reset()
        self.x5_filter.reset()
        restart_reference_and_command(self.reference, self.transfer, initial_measurement,
                                      initial_command_v, command_rate_limit_v_s, self.period_s)
        self.compensation_1_m = 0.0
        self.compensation_2_m_s = 0.0

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        p = self.parameters
        model = p.nominal
        dt = self.period_s
        x1, x2, x3, x4, x5 = measured_states(
            measurement, model.sprung_mass_kg, model.bellow_area_m2
        )
        reference = self.reference.step(t_s, x3, x4, x1, x2)
        e1 = x1 - reference.height_m
        feedback = -p.k1 * e1
        filtered, filtered_rate = self.velocity_filter.step(
            saturate(feedback, p.velocity_command_limit_m_s)
        )
        alpha1 = reference.velocity_m_s + feedback
        x2c = reference.velocity_m_s + filtered
        x2c_rate = reference.acceleration_m_s2 + filtered_rate
        e2 = x2 - x2c
        z1 = e1 - self.compensation_1_m
        alpha2 = -model.f2(x1, x2, x3, x4) - p.k2 * e2 + x2c_rate - z1
        x3c, x3c_rate = self.x5_filter.step(alpha2)
        e3 = x5 - x3c
        z2 = e2 - self.compensation_2_m_s
        voltage = (-model.f3(x1, x2, x3, x4, x5) - p.k3 * e3 + x3c_rate - z2) / model.g3(x1, x3)
        omega1, omega2 = self.compensation_1_m, self.compensation_2_m_s
        self.compensation_1_m = omega1 + dt * (-p.k1 * omega1 + omega2 + (x2c - alpha1))
        self.compensation_2_m_s = omega2 + dt * (-p.k2 * omega2 - omega1 + (x3c - alpha2))
        if not (math.isfinite(voltage) and math.isfinite(self.compensation_2_m_s)):
            return diverged_output(_SIGNALS)
        self.reference.observe_command(abs(voltage) >= p.saturation_bound_v)
        rho = p.performance.rho_m(t_s)  # upper_m and lower_m of the performance function
        return control_output(
            self.transfer.apply(self.pressure_guard.apply(
                saturate(voltage, p.saturation_bound_v), measurement
            )),
            {
                "tracking_error_m": e1,
                "reference_height_m": reference.height_m,
                "funnel_upper_m": p.performance.kappa_upper * rho,
                "funnel_lower_m": -p.performance.kappa_lower * rho,
                "velocity_command_m_s": x2c,
                "x5_command_m_s2": x3c,
                "compensation_1_m": self.compensation_1_m,
                "compensation_2_m_s": self.compensation_2_m_s,
                "x5_m_s2": x5,
                "unsaturated_voltage_v": voltage,
            },
        )
