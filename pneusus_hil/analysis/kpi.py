"""Ride, handling, funnel and actuator KPIs of one closed-loop run.

A run is a mapping of column name to a 1-D float array, all of equal length, sampled uniformly at
the control rate (see :data:`SERIES_COLUMNS`). :func:`compute_kpis` turns it into a flat
``{kpi: value}`` dictionary of floats with the keys of :data:`KPI_DESCRIPTIONS`; a KPI that does
not exist for the run (settling never reached, no sample after the RSD skip) is NaN.

If a column becomes non-finite (a diverged run that was not truncated), every KPI is computed
over the samples before the first non-finite row, and ``duration_s`` says how long that is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from pneusus_hil.analysis.weighting import WEIGHTINGS
from pneusus_hil.control.ppf import PerformanceFunction

SERIES_COLUMNS: tuple[str, ...] = (
    "time_s",
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
    "road_height_m",
    "body_acceleration_m_s2",
    "relative_suspension_deflection",
    "relative_tire_force",
    "valve_voltage_v",
    "tracking_error_m",
)
"""Columns a run provides; :func:`compute_kpis` needs those in :data:`REQUIRED_COLUMNS`."""

FUNNEL_COLUMNS: tuple[str, ...] = ("funnel_upper_m", "funnel_lower_m")
"""The funnel edges a controller reports (m); when a run has both, e1 is judged against them
(a re-planning funnel against itself), otherwise against :attr:`KpiSettings.performance`."""
REPLAN_COLUMN = "funnel_replans"
"""A funnel controller's cumulative re-plan count; ``funnel_replans`` is its last value (0
when the run has no such column)."""

REQUIRED_COLUMNS: tuple[str, ...] = (
    "time_s",
    "body_height_m",
    "body_acceleration_m_s2",
    "relative_suspension_deflection",
    "relative_tire_force",
    "valve_voltage_v",
    "tracking_error_m",
)

COMFORT_METRICS: dict[str, str] = {
    "iso_wk": "rms_acceleration_iso_wk_m_s2",
    "paper_w": "rms_acceleration_paper_w_m_s2",
}
"""Comfort metric name -> the KPI key holding it."""

KPI_DESCRIPTIONS: dict[str, str] = {
    "rms_acceleration_iso_wk_m_s2": "RMS body acceleration, ISO 2631-1 Wk weighted (m/s^2)",
    "rms_acceleration_paper_w_m_s2": "RMS body acceleration, paper W(s) eq. 91 weighted (m/s^2)",
    "rms_body_displacement_m": "RMS body displacement z_s (m)",
    "peak_body_displacement_m": "peak |z_s| (m)",
    "max_abs_rsd": "max |RSD| = |z_s - z_u| / z_R over the run (-)",
    "max_abs_rsd_after_skip": "max |RSD| after the settling skip (-)",
    "max_abs_rtf": "max |RTF| = |F_t| / ((m_s + m_u) g) (-)",
    "ppf_violation_samples": "samples with e1 outside the open funnel the controller reported "
    "(else the settings' funnel) (count)",
    "funnel_replans": "times the controller's funnel re-planned (count)",
    "ppf_min_margin_m": "smallest distance of e1 to the nearer funnel edge, < 0 outside (m)",
    "settling_time_s": "time from which |e1| <= rho_inf to the end, NaN if never (s)",
    "rms_valve_voltage_v": "RMS valve command u (V)",
    "total_variation_valve_voltage_v": "total variation sum |u[k+1] - u[k]| of the command (V)",
    "saturated_fraction": "fraction of samples with |u| at the saturation bound (-)",
    "divergence_time_s": "time the run diverged, NaN if it did not (s)",
    "duration_s": "time span of the analysed samples (s)",
}
"""One line per KPI key: what it is and its unit, for tables."""

_SATURATION_TOLERANCE_V = 1e-9


@dataclass(frozen=True)
class KpiSettings:
    """What the KPIs are measured against.

    Attributes:
        performance: the prescribed-performance funnel rho(t) and kappa bounds (eqs. 28-29).
        saturation_bound_v: u_B in V; |u| >= u_B - 1e-9 V counts as saturated.
        rsd_skip_s: time in s from the start after which ``max_abs_rsd_after_skip`` is taken
            (RSD(0) = 1.25 follows from x1(0) = 0.05 m alone).
        comfort_metric: the headline comfort KPI, "iso_wk" (default) or "paper_w".
    """

    performance: PerformanceFunction = field(default_factory=PerformanceFunction)
    saturation_bound_v: float = 10.0
    rsd_skip_s: float = 0.1
    comfort_metric: str = "iso_wk"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.saturation_bound_v) and self.saturation_bound_v > 0.0):
            raise ValueError(
                f"the saturation bound must be positive, not {self.saturation_bound_v!r} V"
            )
        if not (math.isfinite(self.rsd_skip_s) and self.rsd_skip_s >= 0.0):
            raise ValueError(f"the RSD skip may not be negative, not {self.rsd_skip_s!r} s")
        if self.comfort_metric not in COMFORT_METRICS:
            raise ValueError(
                f"the comfort metric must be one of {', '.join(COMFORT_METRICS)}, "
                f"not {self.comfort_metric!r}"
            )

    @property
    def comfort_kpi_key(self) -> str:
        """KPI key of the headline comfort metric."""
        return COMFORT_METRICS[self.comfort_metric]


def compute_kpis(
    series: Mapping[str, np.ndarray],
    settings: KpiSettings,
    divergence_time_s: float | None = None,
) -> dict[str, float]:
    """KPIs of one run, keyed as :data:`KPI_DESCRIPTIONS`, all floats (NaN where undefined).

    ``series`` holds at least :data:`REQUIRED_COLUMNS`, 1-D arrays of equal length sampled
    uniformly in ``time_s`` (s). ``divergence_time_s`` (s) is reported as is; a diverged run has
    no settling time.
    """
    columns = _checked_columns(series)
    columns = _finite_prefix(columns)
    time_s = columns["time_s"]
    result = dict.fromkeys(KPI_DESCRIPTIONS, math.nan)
    if divergence_time_s is not None:
        result["divergence_time_s"] = float(divergence_time_s)
    if time_s.size < 2:
        return result
    rate_hz = _uniform_rate_hz(time_s)
    result["duration_s"] = float(time_s[-1] - time_s[0])

    acceleration = columns["body_acceleration_m_s2"]
    for metric, key in COMFORT_METRICS.items():
        weighted = WEIGHTINGS[metric].apply(acceleration, rate_hz)
        result[key] = _rms(weighted)

    body = columns["body_height_m"]
    result["rms_body_displacement_m"] = _rms(body)
    result["peak_body_displacement_m"] = float(np.max(np.abs(body)))

    rsd = np.abs(columns["relative_suspension_deflection"])
    result["max_abs_rsd"] = float(np.max(rsd))
    after = (time_s - time_s[0]) >= settings.rsd_skip_s - 1e-9
    if np.any(after):
        result["max_abs_rsd_after_skip"] = float(np.max(rsd[after]))
    result["max_abs_rtf"] = float(np.max(np.abs(columns["relative_tire_force"])))

    error = columns["tracking_error_m"]
    funnel = settings.performance
    if all(name in columns for name in FUNNEL_COLUMNS):
        margin = np.minimum(
            columns["funnel_upper_m"] - error, error - columns["funnel_lower_m"]
        )
    else:
        rho = np.array(funnel.rho_m_values(time_s.tolist()))  # rho_m(t) of every sample
        margin = np.minimum(funnel.kappa_upper * rho - error, error + funnel.kappa_lower * rho)
    result["ppf_violation_samples"] = float(np.count_nonzero(margin <= 0.0))
    replans = columns.get(REPLAN_COLUMN)
    result["funnel_replans"] = float(replans[-1]) if replans is not None else 0.0
    result["ppf_min_margin_m"] = float(np.min(margin))
    if divergence_time_s is None:
        result["settling_time_s"] = _settling_time_s(time_s, error, funnel.rho_inf_m)

    voltage = columns["valve_voltage_v"]
    result["rms_valve_voltage_v"] = _rms(voltage)
    result["total_variation_valve_voltage_v"] = float(np.sum(np.abs(np.diff(voltage))))
    saturated = np.abs(voltage) >= settings.saturation_bound_v - _SATURATION_TOLERANCE_V
    result["saturated_fraction"] = float(np.mean(saturated))
    return result


def _checked_columns(series: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The required columns (and the funnel and re-plan columns where present) as float
    arrays; raise ValueError naming what is wrong."""
    missing = [name for name in REQUIRED_COLUMNS if name not in series]
    if missing:
        raise ValueError(f"the run lacks the column(s) {', '.join(missing)}")
    names = list(REQUIRED_COLUMNS)
    if all(name in series for name in FUNNEL_COLUMNS):
        names += FUNNEL_COLUMNS
    if REPLAN_COLUMN in series:
        names.append(REPLAN_COLUMN)
    columns = {name: np.asarray(series[name], dtype=float) for name in names}
    length = columns["time_s"].shape
    for name, values in columns.items():
        if values.ndim != 1 or values.shape != length:
            raise ValueError(
                f"column {name} has shape {values.shape}; every column must be 1-D of "
                f"length {length[0] if length else 0} like time_s"
            )
    return columns


def _finite_prefix(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The rows before the first row in which any column is NaN or infinite."""
    finite = np.logical_and.reduce([np.isfinite(values) for values in columns.values()])
    if np.all(finite):
        return columns
    end = int(np.argmin(finite))
    return {name: values[:end] for name, values in columns.items()}


def _uniform_rate_hz(time_s: np.ndarray) -> float:
    """Sampling rate in Hz of a uniformly increasing ``time_s``."""
    steps = np.diff(time_s)
    step = float(time_s[-1] - time_s[0]) / (time_s.size - 1)
    if not step > 0.0 or np.max(np.abs(steps - step)) > 1e-6 * step:
        raise ValueError("time_s must increase in equal steps (one sample per control period)")
    return 1.0 / step


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def _settling_time_s(time_s: np.ndarray, error_m: np.ndarray, rho_inf_m: float) -> float:
    """Time of the first sample from which |e1| <= rho_inf to the end; NaN if the last is out."""
    outside = np.flatnonzero(np.abs(error_m) > rho_inf_m)
    if outside.size == 0:
        return float(time_s[0])
    last = int(outside[-1])
    if last == time_s.size - 1:
        return math.nan
    return float(time_s[last + 1])
