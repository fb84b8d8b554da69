"""Sky-hook control through a desired bellow pressure (road-ready baseline).

The valve is a force-*rate* actuator (about 9.8 kN/s at 10 V, CONTROL_NOTES "Rough roads"), so
this law does not try to cancel the whole passive suspension. It asks the bellow for the force

    F_des = s_k k_s (z_s - z_u) + s_c c_a (z_s' - z_u')      cancel the nominal spring and a
                                                             share s_c (default 0.5) of the damper
            - c_sky (z_s' - x_d')                            sky-hook damper towards the reference
            - k_h (z_s - x_d)                                weak height spring towards x_d

(N, positive lifts the body), i.e. the pressure deviation P_des = F_des / A_as (Pa), and tracks
it with a proportional pressure loop on the nominal pressure equation (eq. 8),

    P' = gamma R T q / (A_as h) u - gamma P (z_s' - z_u') / h,   h = z_as0 + z_s - z_u,

    u = A_as h / (gamma R T q) * k_p (P_des - P)  +  A_as / (R T q) * P (z_s' - z_u')

(V): the second term is the bellow volume-change feed-forward, which makes the nominal pressure
loop P' = k_p (P_des - P) while u is not saturated. The result is saturated at +-u_B. Only the
nominal model is used (550 kg, no k_a, no p(t)); the sprung mass does not appear at all, so a
load change does not detune the law. The controller is pure: it has no state, ``t_s`` only
selects the reference.

The reference (x_d in m, x_d' in m/s) is the controllers' common x_d(t)
(:mod:`pneusus_hil.control.reference`: ``parameters.reference``, the constant
``desired_height_m`` by default, or the road-following low-pass of the wheel height); call
:meth:`command` with a reference directly to follow any other.

Bumpless start (``reset(initial_measurement, initial_command_v, command_rate_limit_v_s)``,
:mod:`pneusus_hil.control.base`): the law is static, so only the reference restarts (on the
present wheel height, demand estimate kept) and the command continues from the voltage last
applied (:class:`~pneusus_hil.control.base.CommandTransfer`).

The ride-height balance (:mod:`pneusus_hil.control.balance`, ``[controller]
deflection_balance_*``, as for proposed_road) scales down, after the law and before its
pressure guard, the command that would move the suspension's mean deflection further from
``desired_height_m`` once it is more than 1 cm off; a bumpless start keeps its mean (the
corner's air does not change while the valve is shut), a plain reset starts it at the target.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pneusus_hil.config import reject_unknown_keys, replace_numbers, table
from pneusus_hil.control.balance import deflection_balance
from pneusus_hil.control.base import (
    DEFAULT_COMMAND_RATE_LIMIT_V_S,
    CommandTransfer,
    ControlOutput,
    GuardedStep,
    Measurement,
    PressureGuard,
    control_output,
    diverged_output,
    restart_reference_and_command,
)
from pneusus_hil.control.reference import make_reference
from pneusus_hil.control.saturation import saturate
from pneusus_hil.data_classes import PickledByFields

if TYPE_CHECKING:
    from pneusus_hil.control.parameters import ControllerParameters, NominalModel

_SIGNALS: tuple[str, ...] = (
    "tracking_error_m",
    "reference_height_m",
    "desired_bellow_force_n",
    "desired_bellow_pressure_pa",
    "pressure_error_pa",
    "volume_feedforward_v",
    "unsaturated_voltage_v",
)

_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "spring_share": (0.0, 1.0),
    "damper_share": (0.0, 1.0),
    "skyhook_damping_n_s_m": (0.0, 1e5),
    "height_stiffness_n_m": (0.0, 1e5),
    "pressure_gain_1_s": (1e-3, 1e3),
}


@dataclass(frozen=True)
class SkyhookSettings(PickledByFields):  # native when compiled: read every period
    """Gains of the sky-hook law (scenario TOML ``[controller.skyhook]``), SI.

    Attributes:
        spring_share: s_k, share of the nominal spring force k_s (z_s - z_u) cancelled (-).
        damper_share: s_c, share of the nominal damper force c_a (z_s' - z_u') cancelled (-);
            0.5 per CONTROL_NOTES (cancelling all of it saturates the valve 53-82 % of the time
            on rough roads and does worse).
        skyhook_damping_n_s_m: c_sky, the sky-hook damper on the body's absolute velocity
            relative to the reference rate (N s/m).
        height_stiffness_n_m: k_h, the weak spring pulling the body towards x_d (N/m).
        pressure_gain_1_s: k_p, bandwidth of the proportional pressure loop (1/s); the sampled
            loop needs k_p * period below 1 (0.75 at 200 Hz with the default; 2 is unstable).
    """

    spring_share: float = 1.0
    damper_share: float = 0.5
    skyhook_damping_n_s_m: float = 3000.0
    height_stiffness_n_m: float = 2000.0
    pressure_gain_1_s: float = 150.0

    @classmethod
    def from_table(
        cls, values: Mapping[str, Any], prefix: str = "controller.skyhook.",
        source: str | None = None,
    ) -> SkyhookSettings:
        """Build from a TOML table; unknown fields and out-of-range values are ConfigErrors."""
        values = table(values, prefix.rstrip("."), source)
        reject_unknown_keys(values, tuple(_BOUNDS), prefix, source)
        return replace_numbers(cls(), values, prefix, source, _BOUNDS)


def _settings_of(parameters: ControllerParameters) -> SkyhookSettings:
    """The parameters' sky-hook settings, or the defaults if they carry none."""
    return getattr(parameters, "skyhook", None) or SkyhookSettings()


class SkyhookController(GuardedStep):
    """Sky-hook damper realised as desired-bellow-pressure tracking (nominal model)."""

    name = "skyhook"
    signal_names = _SIGNALS

    def __init__(
        self,
        parameters: ControllerParameters,
        period_s: float,
        settings: SkyhookSettings | None = None,
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f"the control period must be positive, not {period_s!r} s")
        self.parameters = parameters
        self.period_s = period_s
        self.pressure_guard = PressureGuard(
            parameters.nominal, parameters.collapse_horizon_s, parameters.saturation_bound_v
        )
        self.settings = settings or _settings_of(parameters)
        self.reference = make_reference(parameters.reference, parameters.desired_height_m,
                                        period_s)
        self.balance = deflection_balance(parameters, period_s)
        self.transfer = CommandTransfer()

    def reset(
        self,
        initial_measurement: Measurement | None = None,
        initial_command_v: float = 0.0,
        command_rate_limit_v_s: float = DEFAULT_COMMAND_RATE_LIMIT_V_S,
    ) -> None:
        """Only the reference and the ride-height balance have a state (the law itself has
        none). With a measurement: the bumpless start of the module docstring, the balance's
        mean kept."""
        restart_reference_and_command(self.reference, self.transfer, initial_measurement,
                                      initial_command_v, command_rate_limit_v_s, self.period_s)
        if initial_measurement is None:
            self.balance.reset()  # a bumpless start keeps the mean: the corner's, not the law's

    def _step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        sample = self.reference.step(t_s, measurement.wheel_height_m,
                                     measurement.wheel_velocity_m_s, measurement.body_height_m,
                                     measurement.body_velocity_m_s)
        output = self.command(measurement, sample.height_m, sample.velocity_m_s)
        self.reference.observe_command(
            abs(output.valve_voltage_v) >= self.parameters.saturation_bound_v)
        if self.transfer.active and output.valid:
            output = output._replace(
                valve_voltage_v=self.transfer.apply(output.valve_voltage_v))
        return output

    def command(
        self, measurement: Measurement, reference_height_m: float, reference_rate_m_s: float
    ) -> ControlOutput:
        """The saturated valve command for a reference height (m) and its rate (m/s)."""
        model: NominalModel = self.parameters.nominal
        s = self.settings
        z_s = measurement.body_height_m
        v_s = measurement.body_velocity_m_s
        deflection_m = z_s - measurement.wheel_height_m
        deflection_rate_m_s = v_s - measurement.wheel_velocity_m_s
        pressure_pa = measurement.bellow_pressure_pa
        force_n = (
            s.spring_share * model.suspension_stiffness_n_m * deflection_m
            + s.damper_share * model.suspension_damping_n_s_m * deflection_rate_m_s
            - s.skyhook_damping_n_s_m * (v_s - reference_rate_m_s)
            - s.height_stiffness_n_m * (z_s - reference_height_m)
        )
        desired_pa = force_n / model.bellow_area_m2
        gas_rt = model.gas_constant_j_kg_k * model.air_temperature_k
        flow_gain = model.valve_flow_gain_kg_s_v
        height_m = model.bellow_height_m(measurement.body_height_m, measurement.wheel_height_m)
        loop_v = (
            model.bellow_area_m2 * height_m / (model.polytropic_index * gas_rt * flow_gain)
            * s.pressure_gain_1_s * (desired_pa - pressure_pa)
        )
        feedforward_v = model.bellow_area_m2 * pressure_pa * deflection_rate_m_s / (
            gas_rt * flow_gain
        )
        voltage = loop_v + feedforward_v
        if not math.isfinite(voltage):
            return diverged_output(_SIGNALS)
        commanded_v = saturate(voltage, self.parameters.saturation_bound_v)
        if self.balance.enabled:  # the ride-height balance, before the guard (its recovery)
            commanded_v = self.balance.apply(
                commanded_v, measurement.body_height_m - measurement.wheel_height_m,
                measurement.bellow_pressure_pa)
        return control_output(
            self.pressure_guard.apply(commanded_v, measurement),
            {
                "tracking_error_m": z_s - reference_height_m,
                "reference_height_m": reference_height_m,
                "desired_bellow_force_n": force_n,
                "desired_bellow_pressure_pa": desired_pa,
                "pressure_error_pa": desired_pa - pressure_pa,
                "volume_feedforward_v": feedforward_v,
                "unsaturated_voltage_v": voltage,
            },
        )
