"""Discrete LQR on the linearised quarter car with the bellow-pressure state (road-ready baseline).

Model (nominal: 550 kg, no k_a, no p(t); the tire values of Table 2, which the nominal model does
not carry, are in :class:`LqrSettings`). The states are taken relative to the road and to the
operating point, x = (d, z_s', t, z_u', P) with the suspension deflection d = z_s - z_u (m), the
tire deflection t = z_u - z_r (m) and the bellow pressure deviation P (Pa); the road velocity
w = z_r' (m/s) is an unmeasured disturbance::

    d'    = z_s' - z_u'
    z_s'' = (A_as P - k_s d - c_a (z_s' - z_u')) / m_s
    t'    = z_u' - w
    z_u'' = (k_s d + c_a (z_s' - z_u') - A_as P - k_t t - c_t (z_u' - w)) / m_u
    P'    = b0 v,           b0 = gamma R T q / (A_as z_as0)

The last line is exact, not a linearisation: the bellow volume-change term and the height
dependence of eq. (8) are cancelled by feedback, u = (h / z_as0) v + A_as P (z_s' - z_u') / (R T q)
with h = z_as0 + z_s - z_u, so the design input v (V) drives the pressure linearly (the
linearisation of eq. (8) at P = 0 would simply drop the bilinear term).

Cost. The continuous-time cost is

    J = integral of (a / a_ref)^2 + (d / d_ref)^2 + (t / t_ref)^2 + (v / u_ref)^2 dt

with the body acceleration a = C_a x, a row of the model (it depends on the state only; the valve
moves the pressure, not the force, so D_a = 0 and the continuous cross term N = C' W D is zero).
So Q_c = C' W C is a full (not diagonal) matrix. The controller runs at a fixed period T with the
command held (ZOH), and a(t) keeps changing inside a period because P integrates v: the exact
sampled-data equivalent of J (Van Loan's method, integral over one period of the state and input
under ZOH) has a state weight Q_d, an input weight R_d and a non-zero cross weight N_d, all three
passed to ``control.dlqr(A_d, B_d, Q_d, R_d, N_d)`` with (A_d, B_d) the ZOH discretisation. The
design runs once, at construction, for the configured rate.

Measurement. Every state but t comes from the :class:`Measurement`. The road height is not
measured, so t = z_u - z_r is not known either. ``tire_deflection_estimate`` chooses:

* ``"none"`` (default): t = 0, i.e. the tire-deflection column of K is dropped. The closed loop
  with the dropped column is checked by :attr:`LqrDesign.used_closed_loop_eigenvalues` (inside
  the unit circle for the default weights at 200-1000 Hz). It costs comfort: with the true t (an
  oracle that knows the road) ISO class B at 20 m/s improves from about -31 % to -40 % Wk.
* ``"wheel_force"``: t = F_t / k_t with the tire force from the wheel's momentum balance on the
  nominal model, F_t = k_s d + c_a (z_s' - z_u') - A_as P - m_u z_u'', and z_u'' the backward
  difference of the measured wheel velocity (c_t (z_u' - z_r') neglected). Better comfort
  offline (class B about -42 %) but twice the valve total variation, and it differentiates a
  velocity that the HIL measurement path itself estimates from heights: use it with care.

The ride-height balance (:mod:`pneusus_hil.control.balance`, ``[controller]
deflection_balance_*``, as for proposed_road) scales down, after the law and before its
pressure guard, the command that would move the suspension's mean deflection further from
``desired_height_m`` once it is more than 1 cm off; a bumpless start keeps its mean (the
corner's air does not change while the valve is shut), a plain reset starts it at the target.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from mypy_extensions import mypyc_attr

from pneusus_hil.config import choice, reject_unknown_keys, replace_numbers, table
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
from pneusus_hil.errors import ConfigError

if TYPE_CHECKING:
    from pneusus_hil.control.parameters import ControllerParameters, NominalModel

STATE_NAMES: tuple[str, ...] = (
    "suspension_deflection_m",
    "body_velocity_m_s",
    "tire_deflection_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
)
"""The LQR state x, in this order (SI)."""

TIRE_DEFLECTION_INDEX = 2
TIRE_DEFLECTION_ESTIMATES: tuple[str, ...] = ("none", "wheel_force")
_DEFAULT_TIRE_DEFLECTION_ESTIMATE = "none"

_SIGNALS: tuple[str, ...] = (
    "tracking_error_m",
    "reference_height_m",
    "tire_deflection_estimate_m",
    "lqr_voltage_v",
    "volume_feedforward_v",
    "unsaturated_voltage_v",
)

_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "body_acceleration_scale_m_s2": (1e-4, 1e3),
    "suspension_deflection_scale_m": (1e-5, 1.0),
    "tire_deflection_scale_m": (1e-6, 1.0),
    "voltage_scale_v": (1e-3, 1e3),
    "tire_stiffness_n_m": (1.0, 1e8),
    "tire_damping_n_s_m": (0.0, 1e6),
}


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class LqrSettings:
    """Weights and tire data of the LQR design (scenario TOML ``[controller.lqr]``), SI.

    Each weight is 1 / scale^2 (Bryson's rule): a scale is the size of its quantity that costs
    as much as any other quantity at its own scale. The defaults were chosen on ISO 8608 B/C at
    20 m/s and the 5 cm cosine bumps at 1 kHz (full state): a_ref = 0.1 m/s^2 gains about 5 %
    more Wk on class B but saturates 28 % (B) to 64 % (C) of the time; 0.3 m/s^2 gives only about
    -12 %; u_ref = 3 V with a_ref = 0.1 m/s^2 is as timid as 0.3 m/s^2.

    Attributes:
        body_acceleration_scale_m_s2: a_ref, comfort (m/s^2): 0.15.
        suspension_deflection_scale_m: d_ref (m): 0.03, three quarters of the rattle space z_R.
        tire_deflection_scale_m: t_ref (m): 4e-3, about 10 % of the static wheel load on the
            tire spring, 0.1 (m_s + m_u) g / k_t.
        voltage_scale_v: u_ref, the valve effort (V): 10, the saturation bound u_B.
        tire_stiffness_n_m: k_t of the design model (Table 2).
        tire_damping_n_s_m: c_t of the design model (Table 2).
        tire_deflection_estimate: ``"none"`` or ``"wheel_force"`` (see the module docstring).
    """

    body_acceleration_scale_m_s2: float = 0.15
    suspension_deflection_scale_m: float = 0.03
    tire_deflection_scale_m: float = 4e-3
    voltage_scale_v: float = 10.0
    tire_stiffness_n_m: float = 145000.0
    tire_damping_n_s_m: float = 1100.0
    tire_deflection_estimate: str = _DEFAULT_TIRE_DEFLECTION_ESTIMATE

    @classmethod
    def from_table(
        cls, values: Mapping[str, Any], prefix: str = "controller.lqr.",
        source: str | None = None,
    ) -> LqrSettings:
        """Build from a TOML table; unknown fields and out-of-range values are ConfigErrors."""
        values = dict(table(values, prefix.rstrip("."), source))
        reject_unknown_keys(values, (*_BOUNDS, "tire_deflection_estimate"), prefix, source)
        estimate = _DEFAULT_TIRE_DEFLECTION_ESTIMATE
        if "tire_deflection_estimate" in values:
            estimate = choice(
                values.pop("tire_deflection_estimate"), f"{prefix}tire_deflection_estimate",
                TIRE_DEFLECTION_ESTIMATES, source,
            )
        result = replace_numbers(cls(), values, prefix, source, _BOUNDS)
        return dataclasses.replace(result, tire_deflection_estimate=estimate)

    def __post_init__(self) -> None:
        if self.tire_deflection_estimate not in TIRE_DEFLECTION_ESTIMATES:
            raise ValueError(
                f"the tire deflection estimate must be one of "
                f"{', '.join(TIRE_DEFLECTION_ESTIMATES)}, not {self.tire_deflection_estimate!r}"
            )


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass(frozen=True)
class LqrDesign:
    """Result of :func:`design_lqr` (arrays in the units of :data:`STATE_NAMES`, V, s).

    Attributes:
        period_s: the sampling period T.
        a_continuous, b_continuous: the continuous model x' = A x + B v.
        output_matrix: C, rows (body acceleration, suspension deflection, tire deflection).
        output_weights: W = diag(1 / scale^2) of the three outputs.
        input_weight: r = 1 / u_ref^2.
        a_discrete, b_discrete: ZOH discretisation.
        q_discrete, r_discrete, n_discrete: the sampled-data cost weights.
        gain: K (1 x 5), v = -K x.
        riccati: the solution S of the discrete Riccati equation.
        closed_loop_eigenvalues: eig(A_d - B_d K) of the full-state design.
        used_gain: the gain the controller applies: K, with the tire-deflection column set to
            0 when ``tire_deflection_estimate`` is ``"none"``.
        used_closed_loop_eigenvalues: eig(A_d - B_d K_used).
    """

    period_s: float
    a_continuous: np.ndarray
    b_continuous: np.ndarray
    output_matrix: np.ndarray
    output_weights: np.ndarray
    input_weight: float
    a_discrete: np.ndarray
    b_discrete: np.ndarray
    q_discrete: np.ndarray
    r_discrete: np.ndarray
    n_discrete: np.ndarray
    gain: np.ndarray
    riccati: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    used_gain: np.ndarray
    used_closed_loop_eigenvalues: np.ndarray


def continuous_model(
    model: NominalModel, settings: LqrSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the linear quarter car in the states of :data:`STATE_NAMES`.

    C has the rows body acceleration (m/s^2), suspension deflection (m), tire deflection (m).
    """
    ms = model.sprung_mass_kg
    mu = model.unsprung_mass_kg
    ks = model.suspension_stiffness_n_m
    ca = model.suspension_damping_n_s_m
    kt = settings.tire_stiffness_n_m
    ct = settings.tire_damping_n_s_m
    area = model.bellow_area_m2
    b0 = pressure_input_gain(model)
    a = np.array(
        [
            [0.0, 1.0, 0.0, -1.0, 0.0],
            [-ks / ms, -ca / ms, 0.0, ca / ms, area / ms],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [ks / mu, ca / mu, -kt / mu, -(ca + ct) / mu, -area / mu],
            [0.0, 0.0, 0.0, 0.0, 0.0],
        ]
    )
    b = np.array([[0.0], [0.0], [0.0], [0.0], [b0]])
    c = np.vstack([a[1], np.eye(5)[0], np.eye(5)[TIRE_DEFLECTION_INDEX]])
    return a, b, c


def pressure_input_gain(model: NominalModel) -> float:
    """b0 = gamma R T q / (A_as z_as0), the pressure rate per volt at rest (Pa/(s V))."""
    return (
        model.polytropic_index
        * model.gas_constant_j_kg_k
        * model.air_temperature_k
        * model.valve_flow_gain_kg_s_v
        / (model.bellow_area_m2 * model.bellow_initial_height_m)
    )


def sampled_data_cost(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, period_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ZOH discretisation and the exact sampled cost of x' Q x + v' R v (Van Loan 1978).

    Returns (A_d, B_d, Q_d, R_d, N_d) with
    [[Q_d, N_d], [N_d', R_d]] = integral_0^T exp(F' s) diag(Q, R) exp(F s) ds, F = [[A, B], [0, 0]].
    """
    import scipy.linalg

    n, m = b.shape
    f = np.zeros((n + m, n + m))
    f[:n, :n] = a
    f[:n, n:] = b
    weight = scipy.linalg.block_diag(q, r)
    van_loan = np.zeros((2 * (n + m), 2 * (n + m)))
    van_loan[: n + m, : n + m] = -f.T
    van_loan[: n + m, n + m :] = weight
    van_loan[n + m :, n + m :] = f
    exponential = scipy.linalg.expm(van_loan * period_s)
    transition = exponential[n + m :, n + m :]
    discrete_weight = transition.T @ exponential[: n + m, n + m :]
    discrete_weight = 0.5 * (discrete_weight + discrete_weight.T)
    return (
        transition[:n, :n],
        transition[:n, n:],
        discrete_weight[:n, :n],
        discrete_weight[n:, n:],
        discrete_weight[:n, n:],
    )


def design_lqr(model: NominalModel, settings: LqrSettings, period_s: float) -> LqrDesign:
    """The discrete LQR of the module docstring for the sampling period ``period_s`` (s)."""
    import control  # python-control; imported here so that importing this module stays cheap

    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"the control period must be positive, not {period_s!r} s")
    a, b, c = continuous_model(model, settings)
    weights = np.diag(
        [
            settings.body_acceleration_scale_m_s2**-2,
            settings.suspension_deflection_scale_m**-2,
            settings.tire_deflection_scale_m**-2,
        ]
    )
    input_weight = settings.voltage_scale_v**-2
    # Scale the states to comparable sizes (m -> cm-ish, Pa -> 10 kPa) for the Riccati solver;
    # the gain is mapped back to SI below.
    scale = np.diag([1e2, 1e1, 1e3, 1e1, 1e-4])
    inverse = np.linalg.inv(scale)
    a_scaled = scale @ a @ inverse
    b_scaled = scale @ b
    q_scaled = inverse.T @ (c.T @ weights @ c) @ inverse
    ad_s, bd_s, qd_s, rd, nd_s = sampled_data_cost(
        a_scaled, b_scaled, q_scaled, np.array([[input_weight]]), period_s
    )
    gain_scaled, riccati_scaled, _ = control.dlqr(ad_s, bd_s, qd_s, rd, nd_s)
    gain = np.asarray(gain_scaled) @ scale
    a_discrete = inverse @ ad_s @ scale
    b_discrete = inverse @ bd_s
    used = gain.copy()
    if settings.tire_deflection_estimate == "none":
        used[0, TIRE_DEFLECTION_INDEX] = 0.0
    return LqrDesign(
        period_s=period_s,
        a_continuous=a,
        b_continuous=b,
        output_matrix=c,
        output_weights=weights,
        input_weight=input_weight,
        a_discrete=a_discrete,
        b_discrete=b_discrete,
        q_discrete=scale.T @ qd_s @ scale,
        r_discrete=rd,
        n_discrete=scale.T @ nd_s,
        gain=gain,
        riccati=scale.T @ np.asarray(riccati_scaled) @ scale,
        closed_loop_eigenvalues=np.linalg.eigvals(a_discrete - b_discrete @ gain),
        used_gain=used,
        used_closed_loop_eigenvalues=np.linalg.eigvals(a_discrete - b_discrete @ used),
    )


def _settings_of(parameters: ControllerParameters) -> LqrSettings:
    """The parameters' LQR settings, or the defaults if they carry none."""
    return getattr(parameters, "lqr", None) or LqrSettings()


class LqrController(GuardedStep):
    """v = -K (x - x_op) on the measured states, pressure equation linearised by feedback."""

    name = "lqr"
    signal_names = _SIGNALS

    def __init__(
        self,
        parameters: ControllerParameters,
        period_s: float,
        settings: LqrSettings | None = None,
    ) -> None:
        self.parameters = parameters
        self.period_s = period_s
        self.pressure_guard = PressureGuard(
            parameters.nominal, parameters.collapse_horizon_s, parameters.saturation_bound_v
        )
        self.settings = settings or _settings_of(parameters)
        try:
            self.design = design_lqr(parameters.nominal, self.settings, period_s)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as error:
            raise ConfigError(
                "controller.lqr", self.settings, f"the LQR design failed ({error})"
            ) from None
        self._gain = tuple(float(value) for value in self.design.used_gain[0])
        self._estimate_tire = self.settings.tire_deflection_estimate == "wheel_force"
        self._previous_wheel_velocity_m_s: float | None = None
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
        """Forget the previous wheel velocity and restart the reference and the ride-height
        balance (the gain is fixed; the balance's mean starts at its target; a bumpless start
        keeps it).

        With a measurement, a bumpless start (:mod:`pneusus_hil.control.base`): the same, the
        reference keeping its demand estimate, and the command continues from
        ``initial_command_v`` (:class:`~pneusus_hil.control.base.CommandTransfer`)."""
        self._previous_wheel_velocity_m_s = None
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

    def _tire_deflection_m(self, measurement: Measurement) -> float:
        """t estimated from the wheel's momentum balance (0 unless ``"wheel_force"``), m."""
        if not self._estimate_tire:
            return 0.0
        previous = self._previous_wheel_velocity_m_s
        self._previous_wheel_velocity_m_s = measurement.wheel_velocity_m_s
        if previous is None:
            return 0.0
        model = self.parameters.nominal
        wheel_acceleration_m_s2 = (measurement.wheel_velocity_m_s - previous) / self.period_s
        tire_force_n = (
            model.suspension_stiffness_n_m
            * (measurement.body_height_m - measurement.wheel_height_m)
            + model.suspension_damping_n_s_m
            * (measurement.body_velocity_m_s - measurement.wheel_velocity_m_s)
            - model.bellow_area_m2 * measurement.bellow_pressure_pa
            - model.unsprung_mass_kg * wheel_acceleration_m_s2
        )
        return tire_force_n / self.settings.tire_stiffness_n_m

    def command(
        self, measurement: Measurement, reference_height_m: float, reference_rate_m_s: float
    ) -> ControlOutput:
        """The saturated valve command about the operating point of a reference height (m).

        The operating point holds the body at the reference on a flat road: d = x_d,
        z_s' = x_d', t = 0, z_u' = 0 and P = k_s x_d / A_as (quasi-static for a moving x_d).
        """
        model = self.parameters.nominal
        z_s = measurement.body_height_m
        deflection_m = z_s - measurement.wheel_height_m
        deflection_rate_m_s = measurement.body_velocity_m_s - measurement.wheel_velocity_m_s
        pressure_pa = measurement.bellow_pressure_pa
        operating_pressure_pa = (
            model.suspension_stiffness_n_m * reference_height_m / model.bellow_area_m2
        )
        tire_m = self._tire_deflection_m(measurement)
        k = self._gain
        design_v = -(
            k[0] * (deflection_m - reference_height_m)
            + k[1] * (measurement.body_velocity_m_s - reference_rate_m_s)
            + k[2] * tire_m
            + k[3] * measurement.wheel_velocity_m_s
            + k[4] * (pressure_pa - operating_pressure_pa)
        )
        gas_rt = model.gas_constant_j_kg_k * model.air_temperature_k
        height_m = model.bellow_height_m(z_s, measurement.wheel_height_m)
        feedforward_v = (
            model.bellow_area_m2 * pressure_pa * deflection_rate_m_s
            / (gas_rt * model.valve_flow_gain_kg_s_v)
        )
        voltage = height_m / model.bellow_initial_height_m * design_v + feedforward_v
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
                "tire_deflection_estimate_m": tire_m,
                "lqr_voltage_v": design_v,
                "volume_feedforward_v": feedforward_v,
                "unsaturated_voltage_v": voltage,
            },
        )
