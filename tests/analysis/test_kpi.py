"""Run KPIs on synthetic series whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneusus_hil.analysis.kpi import (
    KPI_DESCRIPTIONS,
    SERIES_COLUMNS,
    KpiSettings,
    compute_kpis,
)
from pneusus_hil.analysis.weighting import iso_wk_weighting, paper_weighting
from pneusus_hil.control.ppf import PerformanceFunction

RATE_HZ = 1000.0
SETTINGS = KpiSettings()


def run(duration_s: float = 4.0, **columns: np.ndarray) -> dict[str, np.ndarray]:
    """A quiet run (all zeros, e1 = 0) of ``duration_s`` with ``columns`` overridden."""
    time_s = np.arange(round(duration_s * RATE_HZ) + 1) / RATE_HZ
    series = {name: np.zeros_like(time_s) for name in SERIES_COLUMNS}
    series["time_s"] = time_s
    series.update(columns)
    return series


def times(duration_s: float = 4.0) -> np.ndarray:
    return np.arange(round(duration_s * RATE_HZ) + 1) / RATE_HZ


def test_keys_are_described_and_a_quiet_run_is_all_zero() -> None:
    kpis = compute_kpis(run(), SETTINGS, None)
    assert set(kpis) == set(KPI_DESCRIPTIONS)
    assert all(isinstance(value, float) for value in kpis.values())
    assert kpis["duration_s"] == pytest.approx(4.0)
    assert math.isnan(kpis["divergence_time_s"])
    for key in ("rms_acceleration_iso_wk_m_s2", "max_abs_rsd", "ppf_violation_samples"):
        assert kpis[key] == 0.0
    assert kpis["settling_time_s"] == 0.0
    # e1 = 0: the nearest edge is 0.98 rho at the narrowest point, the end of the run.
    assert kpis["ppf_min_margin_m"] == pytest.approx(0.98 * PerformanceFunction().rho_m(4.0))


@pytest.mark.parametrize("frequency_hz", [1.0, 5.0])
def test_weighted_rms_of_a_sine(frequency_hz: float) -> None:
    # 40 s: the start-up transient of the 0.4 Hz high pass is a small part of the RMS.
    t = times(40.0)
    amplitude = 2.0
    kpis = compute_kpis(
        run(40.0, body_acceleration_m_s2=amplitude * np.sin(2 * math.pi * frequency_hz * t)),
        SETTINGS,
        None,
    )
    for key, weighting in (
        ("rms_acceleration_iso_wk_m_s2", iso_wk_weighting()),
        ("rms_acceleration_paper_w_m_s2", paper_weighting()),
    ):
        gain = abs(weighting.response(frequency_hz)[0])
        assert kpis[key] == pytest.approx(gain * amplitude / math.sqrt(2.0), rel=0.01), key
    # Wk at 1 Hz is 0.482 (ISO 2631-1 Table 3): the two metrics are not interchangeable.
    if frequency_hz == 1.0:
        assert kpis["rms_acceleration_iso_wk_m_s2"] == pytest.approx(0.482 * 2 / 2**0.5, rel=0.01)


def test_displacement_rms_and_peak() -> None:
    t = times(3.0)
    body = -0.01 + 0.02 * np.sin(2 * math.pi * t)  # three whole periods plus the end sample
    kpis = compute_kpis(run(3.0, body_height_m=body), SETTINGS, None)
    # Over 3000 samples of whole periods sum(sin) = 0 and sum(sin^2) = 1500; the last is -0.01.
    mean_square = (3000 * (0.01**2 + 0.02**2 / 2) + 0.01**2) / 3001
    assert kpis["rms_body_displacement_m"] == pytest.approx(math.sqrt(mean_square), rel=1e-9)
    assert kpis["peak_body_displacement_m"] == pytest.approx(0.03)


def test_rsd_overall_and_after_the_skip_and_rtf() -> None:
    t = times(2.0)
    rsd = np.where(t < 0.1, 1.25, 0.6 * np.cos(2 * math.pi * t))  # cos peaks at t = 1 and 2 s
    rtf = np.where(t == 0.5, -0.8, 0.3)
    kpis = compute_kpis(
        run(2.0, relative_suspension_deflection=rsd, relative_tire_force=rtf), SETTINGS, None
    )
    assert kpis["max_abs_rsd"] == 1.25
    assert kpis["max_abs_rsd_after_skip"] == pytest.approx(0.6)
    assert kpis["max_abs_rtf"] == pytest.approx(0.8)
    later = compute_kpis(
        run(2.0, relative_suspension_deflection=rsd), KpiSettings(rsd_skip_s=1.5), None
    )
    assert later["max_abs_rsd_after_skip"] == pytest.approx(0.6)
    short = compute_kpis(run(0.05, relative_suspension_deflection=rsd[:51]), SETTINGS, None)
    assert short["max_abs_rsd"] == 1.25
    assert math.isnan(short["max_abs_rsd_after_skip"])  # no sample after 0.1 s


def test_funnel_exit_is_counted_with_its_margin() -> None:
    funnel = PerformanceFunction()
    t = times(3.0)
    rho = np.array([funnel.rho_m(x) for x in t])
    error = 0.5 * rho
    error[1000:1010] = 1.2 * rho[1000:1010]  # ten samples above the upper edge 0.98 rho
    error[2000] = -0.98 * rho[2000]  # exactly on the lower edge: the funnel is open
    kpis = compute_kpis(run(3.0, tracking_error_m=error), KpiSettings(performance=funnel), None)
    assert kpis["ppf_violation_samples"] == 11
    # Deepest outside: 0.22 rho at the first exit sample (rho decreases).
    assert kpis["ppf_min_margin_m"] == pytest.approx(-0.22 * funnel.rho_m(1.0))


def test_a_reported_funnel_is_judged_against_itself() -> None:
    """A run that carries its funnel edges (a re-planned funnel) is judged against them."""
    funnel = PerformanceFunction()
    t = times(3.0)
    rho = np.array([funnel.rho_m(x) for x in t])
    error = 1.5 * rho  # outside the designed funnel everywhere
    wide = {"funnel_upper_m": 2.0 * rho, "funnel_lower_m": -2.0 * rho}
    kpis = compute_kpis(run(3.0, tracking_error_m=error, **wide), SETTINGS, None)
    assert kpis["ppf_violation_samples"] == 0
    assert kpis["ppf_min_margin_m"] == pytest.approx(float(np.min(0.5 * rho)))
    designed = compute_kpis(run(3.0, tracking_error_m=error), SETTINGS, None)
    assert designed["ppf_violation_samples"] == t.size
    narrow = {"funnel_upper_m": 0.5 * rho, "funnel_lower_m": -0.5 * rho}
    inside = compute_kpis(run(3.0, tracking_error_m=0.6 * rho, **narrow), SETTINGS, None)
    assert inside["ppf_violation_samples"] == t.size  # 0.6 rho is inside 0.98 rho, not 0.5 rho


def test_funnel_replans_are_the_last_cumulative_count() -> None:
    t = times(2.0)
    replans = np.floor(t)  # one re-plan per second: 0, 1, 2
    kpis = compute_kpis(run(2.0, funnel_replans=replans), SETTINGS, None)
    assert kpis["funnel_replans"] == 2.0
    assert compute_kpis(run(2.0), SETTINGS, None)["funnel_replans"] == 0.0


def test_settling_time_of_an_exponential() -> None:
    # |e1| = 0.05 exp(-2 t) reaches rho_inf = 0.0029 m at t = ln(0.05 / 0.0029) / 2 = 1.4237 s.
    t = times(4.0)
    error = 0.05 * np.exp(-2.0 * t) * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    kpis = compute_kpis(run(4.0, tracking_error_m=error), SETTINGS, None)
    crossing = math.log(0.05 / 0.0029) / 2.0
    assert crossing <= kpis["settling_time_s"] < crossing + 1.0 / RATE_HZ
    # A late excursion restarts the clock; ending outside means never settled.
    error[3000] = 0.004
    assert compute_kpis(run(4.0, tracking_error_m=error), SETTINGS, None)[
        "settling_time_s"
    ] == pytest.approx(3.001)
    error[-1] = -0.004
    never = compute_kpis(run(4.0, tracking_error_m=error), SETTINGS, None)
    assert math.isnan(never["settling_time_s"])


def test_valve_rms_total_variation_and_saturation() -> None:
    t = times(2.0)
    sine = 3.0 * np.sin(2 * math.pi * t)  # samples hit the peaks: TV = 4 * 3 V per period
    kpis = compute_kpis(run(2.0, valve_voltage_v=sine), SETTINGS, None)
    assert kpis["rms_valve_voltage_v"] == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-3)
    assert kpis["total_variation_valve_voltage_v"] == pytest.approx(24.0, rel=1e-9)
    assert kpis["saturated_fraction"] == 0.0
    pattern = np.resize([10.0, -10.0, 0.0, 9.99], t.size)  # half of the samples at +-u_B
    pattern[0] = 10.0 - 1e-10  # within the 1e-9 V tolerance
    kpis = compute_kpis(run(2.0, valve_voltage_v=pattern), SETTINGS, None)
    assert kpis["saturated_fraction"] == pytest.approx(np.mean(np.abs(pattern) >= 10.0 - 1e-9))
    assert kpis["saturated_fraction"] == pytest.approx(0.5, abs=1e-3)
    variation = float(np.sum(np.abs(np.diff(pattern))))
    assert kpis["total_variation_valve_voltage_v"] == pytest.approx(variation)
    low = compute_kpis(run(2.0, valve_voltage_v=sine), KpiSettings(saturation_bound_v=3.0), None)
    assert low["saturated_fraction"] == pytest.approx(4 / t.size)  # the peaks +3, -3, +3, -3 V


def test_divergence_is_reported_and_non_finite_rows_are_cut() -> None:
    t = times(2.0)
    body = 0.01 * np.ones_like(t)
    body[1500:] = np.nan
    kpis = compute_kpis(run(2.0, body_height_m=body), SETTINGS, divergence_time_s=1.5)
    assert kpis["divergence_time_s"] == 1.5
    assert kpis["duration_s"] == pytest.approx(1.499)
    assert kpis["peak_body_displacement_m"] == pytest.approx(0.01)
    assert math.isnan(kpis["settling_time_s"])  # a diverged run never settled
    assert all(math.isfinite(v) for k, v in kpis.items() if k != "settling_time_s")


def test_bad_series_are_rejected() -> None:
    series = run(1.0)
    del series["valve_voltage_v"]
    with pytest.raises(ValueError, match="valve_voltage_v"):
        compute_kpis(series, SETTINGS, None)
    with pytest.raises(ValueError, match="relative_tire_force"):
        compute_kpis(run(1.0, relative_tire_force=np.zeros(5)), SETTINGS, None)
    uneven = times(1.0)
    uneven[500:] += 0.0005
    with pytest.raises(ValueError, match="equal steps"):
        compute_kpis(run(1.0, time_s=uneven), SETTINGS, None)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"saturation_bound_v": 0.0}, "saturation bound"),
        ({"rsd_skip_s": -0.1}, "RSD skip"),
        ({"comfort_metric": "rms"}, "comfort metric"),
    ],
)
def test_settings_are_validated(kwargs: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        KpiSettings(**kwargs)
    assert KpiSettings(comfort_metric="paper_w").comfort_kpi_key == "rms_acceleration_paper_w_m_s2"
