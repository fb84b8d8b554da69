"""The model-based estimator's model and its design: states, the ISO 8608 road intensities, the
settings (``[estimator]``), the continuous model, its exact discretisation and the Kalman gains
per road level.

Split from :mod:`pneusus_hil.estimation.model_based`, whose module docstring derives all of it;
that module keeps the filter that runs once per period and re-exports the names here that its
users import from it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm, solve_discrete_are
from scipy.signal import cont2discrete

from pneusus_hil.config import choice, replace_numbers, table
from pneusus_hil.control.parameters import NominalModel
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.bump_stops import (
    BUMP_STOP_BOUNDS,
    BUMP_STOP_FIELDS,
    bump_stop_force_n,
)
from pneusus_hil.estimation.mass import MassIdentificationSettings

#: Indices of the model states.
BODY_HEIGHT, BODY_VELOCITY, WHEEL_HEIGHT, WHEEL_VELOCITY, DISTURBANCE = 0, 1, 2, 3, 4
ROAD_HEIGHT, ROAD_VELOCITY, ROAD_ACCELERATION = 5, 6, 7
ROUGH_HEIGHT, ROUGH_VELOCITY = 8, 9
EXCESS_FORCE = 10
MODEL_STATES = 11

REFERENCE_SPATIAL_FREQUENCY_CYCLES_M = 0.1
"""n0 of ISO 8608, in cycles/m."""

ISO_8608_CLASS_PSD_M3: dict[str, float] = {
    "A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6,
}
"""Geometric-mean displacement PSD G_d(n0) of each ISO 8608 class in m^3 (the same numbers as
the plant emulator's roads; the estimator may not import them)."""

ADAPTIVE, SMOOTH = "adaptive", "smooth"
ROAD_CLASSES: tuple[str, ...] = (ADAPTIVE, SMOOTH, *ISO_8608_CLASS_PSD_M3)
"""Values of ``road_class``: adapt online, the smooth-road filter only, or one ISO class."""

LEVEL_STEP = 2.0
"""Ratio of the road intensities of neighbouring levels (half an ISO class)."""


def iso8608_road_intensity_m2_s(road_class: str, speed_m_s: float) -> float:
    """Two-sided PSD q = 2 pi^2 G_d(n0) n0^2 V of the white road velocity, in m^2/s.

    ISO 8608's one-sided displacement PSD G_d(n) = G_d(n0) (n / n0)^-2 over the spatial
    frequency n (cycles/m), driven at V, is G_z(f) = G_d(n0) n0^2 V / f^2 over the temporal
    frequency f = V n (one-sided, m^2/Hz); the road velocity's one-sided PSD (2 pi f)^2 G_z(f)
    = 4 pi^2 G_d(n0) n0^2 V is white, and a white noise w with E[w(t) w(t + tau)] =
    q delta(tau) has the one-sided PSD 2 q.
    """
    if road_class not in ISO_8608_CLASS_PSD_M3:
        raise ValueError(f"the ISO 8608 road class must be one of "
                         f"{', '.join(ISO_8608_CLASS_PSD_M3)}, not {road_class!r}")
    n0 = REFERENCE_SPATIAL_FREQUENCY_CYCLES_M
    return 2.0 * math.pi**2 * ISO_8608_CLASS_PSD_M3[road_class] * n0**2 * speed_m_s


#: Allowed range of every numeric ``[estimator]`` field (SI units, as in the field names).
_TABLE_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "sprung_mass_kg": (50.0, 5000.0),
    "unsprung_mass_kg": (1.0, 1000.0),
    "suspension_stiffness_n_m": (1.0, 1e7),
    "suspension_damping_n_s_m": (0.0, 1e6),
    "tire_stiffness_n_m": (1.0, 1e8),
    "tire_damping_n_s_m": (0.0, 1e6),
    "bellow_area_m2": (1e-5, 1.0),
    "height_resolution_m": (0.0, 0.01),
    "height_noise_m": (0.0, 0.01),
    "body_disturbance_rate_psd_m2_s5": (1e-9, 1e9),
    "road_jerk_psd_m2_s5": (1e-9, 1e9),
    "body_filter_bandwidth_rad_s": (1e-3, 1e5),
    "wheel_filter_bandwidth_rad_s": (1e-3, 1e5),
    "filter_order": (0, 6),
    "body_filtered_height_variance_m2": (1e-20, 1.0),
    "wheel_filtered_height_variance_m2": (1e-20, 1.0),
    "acquisition_time_s": (0.0, 10.0),
    "initial_disturbance_std_m_s2": (0.0, 1e3),
    "initial_road_velocity_std_m_s": (0.0, 100.0),
    "initial_road_acceleration_std_m_s2": (0.0, 1e4),
    "stiffness_forgetting_time_s": (1e-3, 1e4),
    "stiffness_minimum_deflection_m": (1e-9, 1.0),
    "minimum_stiffness_n_m": (-1e7, 0.0),
    "maximum_stiffness_n_m": (0.0, 1e7),
    "height_blend_bandwidth_rad_s": (0.0, 1e4),
    "maximum_abs_pressure_pa": (1.0, 1e8),
    "speed_m_s": (0.5, 100.0),
    "road_lowest_spatial_frequency_cycles_m": (1e-4, 10.0),
    "road_highest_spatial_frequency_cycles_m": (1e-3, 100.0),
    "rough_wheel_height_variance_m2": (1e-20, 1.0),
    "road_levels_below_class_a": (0, 20),
    "road_levels_above_class_e": (0, 20),
    "road_adaptation_time_s": (1e-3, 100.0),
    "road_level_hysteresis": (0.0, 4.0),
    "pressure_sensor_minimum_pa": (-1e8, 0.0),
    "pressure_sensor_maximum_pa": (0.0, 1e8),
    "saturated_force_rate_psd_n2_s": (1e-6, 1e12),
    "saturated_body_height_variance_m2": (1e-20, 1.0),
    "saturated_hold_s": (0.0, 10.0),
    "implausible_height_residual_m": (1e-4, 10.0),
    "implausible_velocity_m_s": (0.01, 1e3),
    "road_onset_time_s": (1e-4, 100.0),
    "road_onset_ratio": (1.0, 1e6),
    "road_adaptation_delay_s": (0.0, 100.0),
    **BUMP_STOP_BOUNDS,
}
_TEXT_FIELDS = ("road_class",)


@dataclass(frozen=True)
class ModelBasedEstimatorSettings:
    """Model, sensor and tuning of :class:`ModelBasedEstimator`, all SI.

    Attributes:
        sprung_mass_kg: nominal m_s (the controllers' nominal mass).
        unsprung_mass_kg: m_u.
        suspension_stiffness_n_m: k_s (mechanical spring; k_a is identified).
        suspension_damping_n_s_m: c_a.
        tire_stiffness_n_m: k_t (paper Table 2).
        tire_damping_n_s_m: c_t (paper Table 2).
        bellow_area_m2: A_as.
        height_resolution_m: quantisation step of the heights on the bus (the DBC factor).
        height_noise_m: standard deviation of white sensor noise on top of it.
        body_disturbance_rate_psd_m2_s5: PSD of the white rate of the body disturbance d.
        road_jerk_psd_m2_s5: PSD of the smooth road's white jerk.
        body_filter_bandwidth_rad_s: bandwidth of each lag of the body height's filter.
        wheel_filter_bandwidth_rad_s: the same for the wheel height.
        filter_order: number of cascaded first-order lags per height (0: raw heights).
        body_filtered_height_variance_m2: design variance of the filtered body height.
        wheel_filtered_height_variance_m2: design variance of the filtered wheel height (on the
            smooth-road level).
        acquisition_time_s: time after a (re)start in which the raw heights are used too.
        initial_disturbance_std_m_s2: initial uncertainty of d (acquisition design).
        initial_road_velocity_std_m_s: initial uncertainty of the road velocity.
        initial_road_acceleration_std_m_s2: initial uncertainty of the road acceleration.
        stiffness_forgetting_time_s: forgetting time of the k_a estimate.
        stiffness_minimum_deflection_m: deflection amplitude below which the k_a estimate
            adapts more slowly (regularises the least-squares information).
        minimum_stiffness_n_m: lower bound of the k_a estimate.
        maximum_stiffness_n_m: upper bound of the k_a estimate.
        height_blend_bandwidth_rad_s: a of the output height h' = v + a (z_s - h).
        maximum_abs_pressure_pa: a pressure further from 0 than this is not plausible and
            holds the last one (the DBC range is -2e5..4e5 Pa).
        road_class: ``"adaptive"`` (the road level follows the innovation), ``"smooth"`` (the
            smooth-road filter only) or an ISO 8608 class ``"A"`` .. ``"E"`` at ``speed_m_s``.
        speed_m_s: vehicle speed V: sets the rough road's band edges 2 pi n V and, with a fixed
            class, its intensity; the adaptive levels are half classes at this speed.
        road_lowest_spatial_frequency_cycles_m: lower band edge n_l of the rough road.
        road_highest_spatial_frequency_cycles_m: upper band edge n_h of the rough road.
        rough_wheel_height_variance_m2: design variance of the raw wheel height on the rough
            levels (the wheel is corrected with its raw height there, the body keeps its lags).
        road_levels_below_class_a: adaptive levels below class A (half classes; 6: A / 8).
        road_levels_above_class_e: adaptive levels above class E (1: 2 E).
        road_adaptation_time_s: time constant of the innovation power the level follows.
        road_level_hysteresis: how far (in level steps, beyond half a step) the estimated
            intensity must leave the current level before the level changes.
        pressure_sensor_minimum_pa: lowest pressure the sensor reports (the DBC range); a
            sample at or below it is saturated: the bellow force is then at least that far
            out and the rest is estimated (module doc).
        pressure_sensor_maximum_pa: highest pressure the sensor reports.
        saturated_force_rate_psd_n2_s: PSD of the white rate of the bellow force beyond a
            saturated pressure sample.
        saturated_hold_s: time in s the filter stays in its saturated mode after the last
            saturated sample (module doc: a reading that touches the limit every few periods).
        implausible_height_residual_m: a body height estimate further than this (m) from the
            accepted measured one, or
        implausible_velocity_m_s: a body velocity estimate beyond this (m/s), is not an
            estimate any more: the model restarts from the kinematic one (counted).
        compression_stop_gap_m: free compression from ride height before the jounce stop.
        rebound_stop_gap_m: free extension from ride height before the rebound stop.
        bump_stop_stiffness_n_m: k of both stops, F = k e + k3 e^3 for penetration e; with
            both rates 0 (the default: the paper's corner has none) the model has no stops.
        bump_stop_cubic_stiffness_n_m3: k3 of both stops (module doc of
            :mod:`pneusus_hil.estimation.model_based`, "Bump stops").
        mass: the identification of the sprung mass (:mod:`pneusus_hil.estimation.mass`;
            ``[estimator.mass]``); the model's ``sprung_mass_kg`` is its prior.
    """

    sprung_mass_kg: float = 550.0
    unsprung_mass_kg: float = 60.0
    suspension_stiffness_n_m: float = 16000.0
    suspension_damping_n_s_m: float = 2300.0
    tire_stiffness_n_m: float = 145000.0
    tire_damping_n_s_m: float = 1100.0
    bellow_area_m2: float = 0.0047
    height_resolution_m: float = 1e-5
    height_noise_m: float = 0.0
    body_disturbance_rate_psd_m2_s5: float = 1.0
    road_jerk_psd_m2_s5: float = 50.0
    body_filter_bandwidth_rad_s: float = 50.0
    wheel_filter_bandwidth_rad_s: float = 100.0
    filter_order: int = 3
    body_filtered_height_variance_m2: float = 1e-8
    wheel_filtered_height_variance_m2: float = 1e-8
    acquisition_time_s: float = 0.05
    initial_disturbance_std_m_s2: float = 0.3
    initial_road_velocity_std_m_s: float = 0.15
    initial_road_acceleration_std_m_s2: float = 1.0
    stiffness_forgetting_time_s: float = 1.0
    stiffness_minimum_deflection_m: float = 1e-3
    minimum_stiffness_n_m: float = -8000.0
    maximum_stiffness_n_m: float = 16000.0
    height_blend_bandwidth_rad_s: float = 5.0
    maximum_abs_pressure_pa: float = 1e6
    road_class: str = ADAPTIVE
    speed_m_s: float = 20.0
    road_lowest_spatial_frequency_cycles_m: float = 0.011
    road_highest_spatial_frequency_cycles_m: float = 2.83
    rough_wheel_height_variance_m2: float = 1e-10
    road_levels_below_class_a: int = 6
    road_levels_above_class_e: int = 1
    road_adaptation_time_s: float = 0.2
    road_level_hysteresis: float = 0.25
    pressure_sensor_minimum_pa: float = -204000.0
    pressure_sensor_maximum_pa: float = 1368000.0
    saturated_force_rate_psd_n2_s: float = 2e7
    saturated_body_height_variance_m2: float = 1e-10
    saturated_hold_s: float = 0.05
    implausible_height_residual_m: float = 0.05
    implausible_velocity_m_s: float = 5.0
    road_onset_time_s: float = 0.005
    road_onset_ratio: float = 16.0
    road_adaptation_delay_s: float = 0.25
    compression_stop_gap_m: float = 0.04
    rebound_stop_gap_m: float = 0.04
    bump_stop_stiffness_n_m: float = 0.0
    bump_stop_cubic_stiffness_n_m3: float = 0.0
    mass: MassIdentificationSettings = field(default_factory=MassIdentificationSettings)

    def __post_init__(self) -> None:
        positive = (
            "sprung_mass_kg", "unsprung_mass_kg", "suspension_stiffness_n_m",
            "tire_stiffness_n_m", "bellow_area_m2", "body_disturbance_rate_psd_m2_s5",
            "road_jerk_psd_m2_s5", "body_filter_bandwidth_rad_s", "wheel_filter_bandwidth_rad_s",
            "body_filtered_height_variance_m2", "wheel_filtered_height_variance_m2",
            "stiffness_forgetting_time_s", "stiffness_minimum_deflection_m",
            "maximum_abs_pressure_pa", "speed_m_s", "road_lowest_spatial_frequency_cycles_m",
            "rough_wheel_height_variance_m2", "road_adaptation_time_s",
            "saturated_force_rate_psd_n2_s", "implausible_height_residual_m",
            "implausible_velocity_m_s",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive")
        non_negative = (
            "suspension_damping_n_s_m", "tire_damping_n_s_m", "height_noise_m",
            "acquisition_time_s", "initial_disturbance_std_m_s2",
            "initial_road_velocity_std_m_s", "initial_road_acceleration_std_m_s2",
            "height_blend_bandwidth_rad_s", "road_levels_below_class_a",
            "road_levels_above_class_e", "road_level_hysteresis", "saturated_hold_s",
            *BUMP_STOP_FIELDS,
        )
        for name in non_negative:
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must not be negative")
        if not self.measurement_variance_m2 > 0.0:
            raise ValueError("the height resolution or the height noise must be positive")
        if not 0 <= self.filter_order <= 6:
            raise ValueError("filter_order must be 0..6")
        if not self.minimum_stiffness_n_m <= 0.0 <= self.maximum_stiffness_n_m:
            raise ValueError("the k_a bounds must enclose 0")
        if self.road_class not in ROAD_CLASSES:
            raise ValueError(f"road_class must be one of {', '.join(ROAD_CLASSES)}")
        if not self.pressure_sensor_minimum_pa < 0.0 < self.pressure_sensor_maximum_pa:
            raise ValueError("the pressure sensor's range must enclose 0")
        if not (self.road_highest_spatial_frequency_cycles_m
                > self.road_lowest_spatial_frequency_cycles_m):
            raise ValueError("the rough road's band needs lowest < highest spatial frequency")

    @property
    def measurement_variance_m2(self) -> float:
        """Variance of one raw height sample's error in m^2 (quantisation plus noise)."""
        return self.height_resolution_m**2 / 12.0 + self.height_noise_m**2

    @property
    def has_bump_stops(self) -> bool:
        """Whether the model has bump stops (a rate above 0)."""
        return self.bump_stop_stiffness_n_m > 0.0 or self.bump_stop_cubic_stiffness_n_m3 > 0.0

    def bump_stop_force_n(self, deflection_m: float) -> float:
        """The stops' force up on the body (N) at the deflection ``deflection_m`` (m)."""
        return bump_stop_force_n(deflection_m, self.compression_stop_gap_m,
                                 self.rebound_stop_gap_m, self.bump_stop_stiffness_n_m,
                                 self.bump_stop_cubic_stiffness_n_m3)

    @property
    def road_intensities_m2_s(self) -> tuple[float, ...]:
        """The road intensity q (m^2/s) of every level the filter may run at: 0 (the smooth
        road) first, then, for ``road_class = "adaptive"``, half ISO classes at ``speed_m_s``
        from ``road_levels_below_class_a`` below class A to ``road_levels_above_class_e``
        above class E; a fixed class has only its own level besides 0, ``"smooth"`` none."""
        if self.road_class == SMOOTH:
            return (0.0,)
        if self.road_class != ADAPTIVE:
            return (0.0, iso8608_road_intensity_m2_s(self.road_class, self.speed_m_s))
        class_a = iso8608_road_intensity_m2_s("A", self.speed_m_s)
        steps_a_to_e = round(math.log(ISO_8608_CLASS_PSD_M3["E"] / ISO_8608_CLASS_PSD_M3["A"])
                             / math.log(LEVEL_STEP))
        exponents = range(-self.road_levels_below_class_a,
                          steps_a_to_e + self.road_levels_above_class_e + 1)
        return (0.0, *(class_a * LEVEL_STEP**k for k in exponents))

    @property
    def start_level(self) -> int:
        """The level a (re)start begins with: the fixed class's, else the smooth road's."""
        return 1 if self.road_class in ISO_8608_CLASS_PSD_M3 else 0

    @classmethod
    def from_table(cls, values: Mapping[str, Any], nominal: NominalModel,
                   prefix: str = "estimator.",
                   source: str | None = None) -> ModelBasedEstimatorSettings:
        """The daemon's ``[estimator]`` table: changes to :meth:`from_nominal` of ``nominal``;
        unknown fields and out-of-range values are ConfigErrors naming the field."""
        numbers = {key: value for key, value in values.items()
                   if key not in _TEXT_FIELDS and key != "mass"}
        texts: dict[str, Any] = {}
        if "mass" in values:
            texts["mass"] = MassIdentificationSettings.from_table(
                table(values["mass"], f"{prefix}mass", source), f"{prefix}mass.", source)
        if "road_class" in values:
            texts["road_class"] = choice(values["road_class"], f"{prefix}road_class",
                                         ROAD_CLASSES, source)
        try:
            base = cls.from_nominal(nominal)
            if texts:
                base = cls(**{**_fields(base), **texts})
            return replace_numbers(base, numbers, prefix, source, _TABLE_BOUNDS)
        except ConfigError:
            raise
        except ValueError as error:  # a combination rejected by __post_init__
            raise ConfigError(prefix.rstrip("."), dict(values), str(error), source) from None

    @classmethod
    def from_nominal(cls, nominal: NominalModel, **changes: Any) -> ModelBasedEstimatorSettings:
        """The defaults with the controllers' nominal model (mass, springs, area)."""
        return cls(
            sprung_mass_kg=nominal.sprung_mass_kg,
            unsprung_mass_kg=nominal.unsprung_mass_kg,
            suspension_stiffness_n_m=nominal.suspension_stiffness_n_m,
            suspension_damping_n_s_m=nominal.suspension_damping_n_s_m,
            bellow_area_m2=nominal.bellow_area_m2,
            **changes,
        )


def _fields(settings: ModelBasedEstimatorSettings) -> dict[str, Any]:
    return {name: getattr(settings, name) for name in settings.__dataclass_fields__}


def road_band_rad_s(settings: ModelBasedEstimatorSettings) -> tuple[float, float]:
    """The rough road's band edges (omega_l, omega_h) = 2 pi V (n_l, n_h) in rad/s."""
    s = settings
    return (2.0 * math.pi * s.speed_m_s * s.road_lowest_spatial_frequency_cycles_m,
            2.0 * math.pi * s.speed_m_s * s.road_highest_spatial_frequency_cycles_m)


def continuous_model(
    settings: ModelBasedEstimatorSettings, road_intensity_m2_s: float = 0.0,
    saturated: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, Q, C) of the quarter-car model of the module docstring, continuous time.

    B has three columns: the bellow force A P and the identified stiffness force F_k (N), and
    a known body acceleration (m/s^2: the identified mass's correction); Q is
    the process-noise spectral density with the rough road's white velocity of two-sided PSD
    ``road_intensity_m2_s`` and, when the pressure sensor is ``saturated``, the white rate of
    the bellow force beyond it; C picks the two heights.
    """
    s = settings
    ms, mu = s.sprung_mass_kg, s.unsprung_mass_kg
    ks, ca, kt, ct = (
        s.suspension_stiffness_n_m, s.suspension_damping_n_s_m,
        s.tire_stiffness_n_m, s.tire_damping_n_s_m,
    )
    low, high = road_band_rad_s(s)
    a = np.zeros((MODEL_STATES, MODEL_STATES))
    a[BODY_HEIGHT, BODY_VELOCITY] = 1.0
    a[BODY_VELOCITY, [BODY_HEIGHT, BODY_VELOCITY, WHEEL_HEIGHT, WHEEL_VELOCITY]] = (
        -ks / ms, -ca / ms, ks / ms, ca / ms,
    )
    a[BODY_VELOCITY, DISTURBANCE] = 1.0
    a[BODY_VELOCITY, EXCESS_FORCE] = 1.0 / ms
    a[WHEEL_VELOCITY, EXCESS_FORCE] = -1.0 / mu
    a[WHEEL_HEIGHT, WHEEL_VELOCITY] = 1.0
    a[WHEEL_VELOCITY, [BODY_HEIGHT, BODY_VELOCITY, WHEEL_HEIGHT, WHEEL_VELOCITY]] = (
        ks / mu, ca / mu, -(ks + kt) / mu, -(ca + ct) / mu,
    )
    a[WHEEL_VELOCITY, [ROAD_HEIGHT, ROAD_VELOCITY]] = kt / mu, ct / mu
    a[WHEEL_VELOCITY, [ROUGH_HEIGHT, ROUGH_VELOCITY]] = kt / mu, ct / mu
    a[ROAD_HEIGHT, ROAD_VELOCITY] = 1.0
    a[ROAD_VELOCITY, ROAD_ACCELERATION] = 1.0
    a[ROUGH_HEIGHT, ROUGH_VELOCITY] = 1.0
    a[ROUGH_VELOCITY, [ROUGH_HEIGHT, ROUGH_VELOCITY]] = -low * high, -(low + high)
    b = np.zeros((MODEL_STATES, 3))
    b[BODY_VELOCITY] = 1.0 / ms, -1.0 / ms, 1.0
    b[WHEEL_VELOCITY] = -1.0 / mu, 1.0 / mu, 0.0
    q = np.zeros((MODEL_STATES, MODEL_STATES))
    q[DISTURBANCE, DISTURBANCE] = s.body_disturbance_rate_psd_m2_s5
    q[ROAD_ACCELERATION, ROAD_ACCELERATION] = s.road_jerk_psd_m2_s5
    q[ROUGH_VELOCITY, ROUGH_VELOCITY] = high**2 * road_intensity_m2_s
    if saturated:
        q[EXCESS_FORCE, EXCESS_FORCE] = s.saturated_force_rate_psd_n2_s
        q[DISTURBANCE, DISTURBANCE] = 0.0
    c = np.zeros((2, MODEL_STATES))
    c[0, BODY_HEIGHT] = 1.0
    c[1, WHEEL_HEIGHT] = 1.0
    return a, b, q, c


#: Columns of a gain: the innovations of the filtered body and wheel heights, then of the raw
#: body and wheel heights.
FILTERED_BODY, FILTERED_WHEEL, RAW_BODY, RAW_WHEEL = 0, 1, 2, 3


@dataclass(frozen=True)
class FilterDesign:
    """The discrete filter of one road level for one sample period (numpy arrays).

    The augmented state is the model state followed by the model's copy of each height's
    filter chain (body chain, then wheel chain). ``transition`` and ``input`` advance it by one
    period. ``gain`` (N x 4) multiplies the innovations of the filtered body and wheel heights
    and of the raw body and wheel heights (columns :data:`FILTERED_BODY` .. :data:`RAW_WHEEL`;
    the smooth level uses the filtered heights, a rough level the filtered body and the raw
    wheel height); ``filtered_gain`` is its first two columns. ``acquisition_gains`` holds, per
    step after a (re)start at this level, the N x 4 gain. ``lag_coefficient`` is
    exp(-bandwidth dt) of the body and wheel lags. ``wheel_innovation_sensitivity_s`` (smooth
    level only, else NaN) is d E[nu^2] / d q of the raw wheel height's one-step prediction
    error nu under this level's gains: how much a rough road of intensity q adds to it.
    """

    dt_s: float
    road_intensity_m2_s: float
    transition: np.ndarray
    input: np.ndarray
    filtered_output: np.ndarray
    gain: np.ndarray
    acquisition_gains: tuple[np.ndarray, ...]
    lag_coefficient: tuple[float, float]
    spectral_radius: float
    wheel_innovation_sensitivity_s: float

    @property
    def filtered_gain(self) -> np.ndarray:
        """The steady-state gain of the filtered heights' innovations (N x 2)."""
        return self.gain[:, :2]

    @property
    def slowest_error_pole_rad_s(self) -> float:
        """-ln(spectral radius) / dt of the steady-state error dynamics, rad/s."""
        return -math.log(self.spectral_radius) / self.dt_s


@dataclass(frozen=True)
class Discretisation:
    """The model of :func:`continuous_model` for one sample period, augmented with the model's
    copy of the height filters (every road level shares it).

    ``noise`` holds the discrete process-noise covariance of each white noise at unit PSD
    (the discretisation is linear in the PSD): ``"disturbance"``, ``"jerk"`` (smooth road),
    ``"road"`` (the rough road's velocity) and ``"force"`` (the force beyond a saturated
    pressure sensor).
    """

    dt_s: float
    transition: np.ndarray
    input: np.ndarray
    filtered_output: np.ndarray
    raw_output: np.ndarray
    lag_coefficient: tuple[float, float]
    noise: Mapping[str, np.ndarray]


def discretise(settings: ModelBasedEstimatorSettings, dt_s: float) -> Discretisation:
    """Exact zero-order-hold discretisation for ``dt_s`` (noise by Van Loan's method) and the
    augmentation with the height filters."""
    s = settings
    a_c, b_c, _, c = continuous_model(s)
    n = MODEL_STATES
    transition = expm(a_c * dt_s)
    _, input_d, *_ = cont2discrete((a_c, b_c, np.eye(n), np.zeros((n, 3))), dt_s, method="zoh")
    order = s.filter_order
    size = n + 2 * order
    aug = np.zeros((size, size))
    aug[:n, :n] = transition
    aug_input = np.zeros((size, 3))
    aug_input[:n] = input_d
    output = np.zeros((2, size))
    lags = (
        math.exp(-s.body_filter_bandwidth_rad_s * dt_s),
        math.exp(-s.wheel_filter_bandwidth_rad_s * dt_s),
    )
    for channel in range(2):
        lag = lags[channel]
        base = n + channel * order
        # Each lag takes the new value of the one before it: g_i(k+1) = lag g_i(k)
        # + (1 - lag) g_{i-1}(k+1), with g_{-1}(k+1) = C x(k+1) = C (A x(k) + B u(k)).
        feed_row = np.zeros(size)
        feed_row[:n] = c[channel] @ transition
        feed_input = c[channel] @ input_d
        for stage in range(order):
            row = (1.0 - lag) * feed_row
            row[base + stage] += lag
            aug[base + stage] = row
            aug_input[base + stage] = (1.0 - lag) * feed_input
            feed_row, feed_input = row, aug_input[base + stage]
        if order:
            output[channel, base + order - 1] = 1.0
        else:
            output[channel, :n] = c[channel]
    raw_output = np.zeros((2, size))
    raw_output[:, :n] = c
    _, high = road_band_rad_s(s)
    noise: dict[str, np.ndarray] = {}
    for name, index, psd in (("disturbance", DISTURBANCE, 1.0), ("jerk", ROAD_ACCELERATION, 1.0),
                             ("road", ROUGH_VELOCITY, high**2), ("force", EXCESS_FORCE, 1.0)):
        q_c = np.zeros((n, n))
        q_c[index, index] = 1.0  # a unit entry keeps the exponential's norm small
        augmented = np.zeros((size, size))
        augmented[:n, :n] = psd * _van_loan(a_c, q_c, dt_s)[1]
        noise[name] = augmented
    return Discretisation(dt_s, aug, aug_input, output, raw_output, lags, noise)


def design_filter(settings: ModelBasedEstimatorSettings, dt_s: float,
                  road_intensity_m2_s: float = 0.0, acquisition: bool = True,
                  saturated: bool = False,
                  discretisation: Discretisation | None = None) -> FilterDesign:
    """Design the gains of the road level of intensity ``road_intensity_m2_s`` (0: the smooth
    road) for the sample period ``dt_s``, for a ``saturated`` pressure sensor or not, and,
    with ``acquisition``, the gains of a (re)start at that level. ``discretisation`` (of the
    same settings and period) saves recomputing it."""
    s = settings
    smooth = road_intensity_m2_s == 0.0
    d = discretisation if discretisation is not None else discretise(s, dt_s)
    aug, output, raw_output, lags = d.transition, d.filtered_output, d.raw_output, d.lag_coefficient
    aug_input = d.input
    size = len(aug)
    noise = (0.0 if saturated else s.body_disturbance_rate_psd_m2_s5) * d.noise["disturbance"]
    noise = noise + s.road_jerk_psd_m2_s5 * d.noise["jerk"]
    noise = noise + road_intensity_m2_s * d.noise["road"]
    if saturated:
        noise = noise + s.saturated_force_rate_psd_n2_s * d.noise["force"]
    every_output = np.vstack([output, raw_output])
    # States without noise and gain are left out of the design: the rough road on the
    # smooth level (it stays 0), the force beyond the pressure sensor's range while it is in
    # range (0), and the body disturbance while it is saturated (it holds: a constant excess
    # force, body disturbance and road offset could not be told apart).
    idle = ({ROUGH_HEIGHT, ROUGH_VELOCITY} if smooth else set()) | (
        {DISTURBANCE} if saturated else {EXCESS_FORCE})
    states = [i for i in range(size) if i not in idle]
    if smooth:
        used = [FILTERED_BODY, FILTERED_WHEEL]
        variances = [s.body_filtered_height_variance_m2, s.wheel_filtered_height_variance_m2]
    else:
        used = [FILTERED_BODY, RAW_WHEEL]
        variances = [s.body_filtered_height_variance_m2,
                     s.measurement_variance_m2 + s.rough_wheel_height_variance_m2]
    if saturated:
        used.append(RAW_BODY)
        variances.append(s.measurement_variance_m2 + s.saturated_body_height_variance_m2)
    sub = np.ix_(states, states)
    h = every_output[np.ix_(used, states)]
    r = np.diag(variances)
    covariance = prior_covariance(aug[sub], h, noise[sub] + 1e-30 * np.eye(len(states)), r)
    sub_gain = covariance @ h.T @ np.linalg.inv(h @ covariance @ h.T + r)
    radius = float(max(abs(np.linalg.eigvals(aug[sub] - sub_gain @ h @ aug[sub]))))
    gain = np.zeros((size, 4))
    gain[np.ix_(states, used)] = sub_gain
    full_covariance = np.zeros((size, size))
    full_covariance[sub] = covariance
    sensitivity = math.nan
    if smooth and not saturated:
        closed = aug @ (np.eye(size) - gain @ every_output)
        sensitivity = float(stationary_covariance(closed, d.noise["road"])[WHEEL_HEIGHT,
                                                                           WHEEL_HEIGHT])
    acquisition_gains: list[np.ndarray] = []
    steps = round(s.acquisition_time_s / dt_s) if acquisition else 0
    covariance = full_covariance
    covariance[DISTURBANCE, DISTURBANCE] += s.initial_disturbance_std_m_s2**2
    covariance[ROAD_VELOCITY, ROAD_VELOCITY] += s.initial_road_velocity_std_m_s**2
    covariance[ROAD_ACCELERATION, ROAD_ACCELERATION] += s.initial_road_acceleration_std_m_s2**2
    filtered_variances = [s.body_filtered_height_variance_m2, s.wheel_filtered_height_variance_m2]
    for step in range(steps):
        covariance = aug @ covariance @ aug.T + noise
        weight = 1.0 - step / steps
        variance = np.diag([*filtered_variances, *[s.measurement_variance_m2 / weight] * 2])
        step_gain = covariance @ every_output.T @ np.linalg.inv(
            every_output @ covariance @ every_output.T + variance)
        covariance = (np.eye(size) - step_gain @ every_output) @ covariance
        covariance = 0.5 * (covariance + covariance.T)
        acquisition_gains.append(step_gain)
    return FilterDesign(dt_s, road_intensity_m2_s, aug, aug_input, output, gain,
                        tuple(acquisition_gains), lags, radius, sensitivity)


def prior_covariance(transition: np.ndarray, output: np.ndarray, noise: np.ndarray,
                     variance: np.ndarray) -> np.ndarray:
    """The steady-state prior covariance P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q.

    Solved by the structure-preserving doubling algorithm (each iteration doubles the number
    of Riccati steps; 9 to 14 iterations here, under a millisecond for 17 states, where
    ``scipy.linalg.solve_discrete_are`` takes 2 to 50 ms): with A = F', G = H' R^-1 H and
    X = Q, iterate W = I + G X, X += A' X W^-1 A, G += A W^-1 G A', A = A W^-1 A until X
    changes by less than 1e-13 of itself. If it does not converge in 80 iterations, SciPy's
    solver answers instead.
    """
    size = len(transition)
    identity = np.eye(size)
    a = transition.T.copy()
    g = output.T @ np.linalg.solve(variance, output)
    x = noise.copy()
    for _ in range(80):
        w = identity + g @ x
        w_a = np.linalg.solve(w, a)
        w_g = np.linalg.solve(w, g)
        updated = x + a.T @ x @ w_a
        g = g + a @ w_g @ a.T
        a = a @ w_a
        if np.abs(updated - x).max() <= 1e-13 * np.abs(updated).max():
            return 0.5 * (updated + updated.T)
        x = updated
    with warnings.catch_warnings():
        # The integrators of d and of the smooth road put eigenvalues at exactly 1; SciPy
        # then perturbs the pencil and says so.
        warnings.filterwarnings("ignore", message='Input "a" has an eigenvalue pair',
                                category=RuntimeWarning)
        return solve_discrete_are(transition.T, output.T, noise, variance)


def stationary_covariance(transition: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """X = F X F' + Q for a stable F, by Smith's doubling: X += A X A', A = A A (each
    iteration doubles the number of terms of X = sum F^k Q F'^k) until X changes by less than
    1e-13 of itself, at most 60 iterations (2^60 steps)."""
    a = transition.copy()
    x = noise.copy()
    for _ in range(60):
        step = a @ x @ a.T
        x = x + step
        a = a @ a
        if np.abs(step).max() <= 1e-13 * np.abs(x).max():
            break
    return 0.5 * (x + x.T)


def _van_loan(a: np.ndarray, q: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discrete transition and process-noise covariance of x' = A x + w, E[w w'] = Q."""
    n = len(a)
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = q
    block[n:, n:] = a.T
    exponential = expm(block * dt_s)
    transition = exponential[n:, n:].T
    process = transition @ exponential[:n, n:]
    return transition, 0.5 * (process + process.T)
