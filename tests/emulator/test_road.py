"""Road profiles: the (1 - cos) bump, the level step and the seeded ISO 8608 random road."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import signal

from plant_emulator.road import (
    ISO_8608_CLASS_PSD_M3,
    BumpRoad,
    Iso8608Road,
    StepRoad,
    iso8608_displacement_psd_m3,
)
from plant_emulator.scenario import PlantScenario, plant_fields_from_toml
from pneusus_hil.errors import ConfigError


def test_bump_shape_and_extent() -> None:
    bump = BumpRoad(amplitude_m=0.04, length_m=2.0, speed_m_s=10.0, start_time_s=0.5)
    assert bump.duration_s == pytest.approx(0.2)
    assert bump.height_m(0.49) == 0.0
    assert bump.height_m(0.71) == 0.0
    assert bump.velocity_m_s(0.49) == 0.0
    assert bump.velocity_m_s(0.71) == 0.0
    assert bump.height_m(0.6) == pytest.approx(0.04)  # crest at L / 2
    assert bump.height_m(0.55) == pytest.approx(0.02)  # a/2 (1 - cos(pi/2)) at L / 4
    # V = 10 m/s, L = 2 m: peak slope a/2 * 2 pi V / L at the quarter point.
    assert bump.velocity_m_s(0.55) == pytest.approx(0.02 * 2.0 * math.pi * 5.0)


def test_bump_velocity_is_the_derivative_of_the_height() -> None:
    bump = BumpRoad(amplitude_m=-0.03, length_m=3.0, speed_m_s=15.0, start_time_s=0.1)
    h = 1e-6
    for t_s in np.linspace(0.1 + 1e-4, 0.3 - 1e-4, 17):
        numeric = (bump.height_m(t_s + h) - bump.height_m(t_s - h)) / (2.0 * h)
        assert bump.velocity_m_s(t_s) == pytest.approx(numeric, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"length_m": 0.0}, "bump length"),
        ({"speed_m_s": -1.0}, "vehicle speed"),
        ({"start_time_s": -0.1}, "start time"),
        ({"amplitude_m": math.nan}, "amplitude"),
    ],
)
def test_bump_rejects_bad_fields(kwargs: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        BumpRoad(**kwargs)


def test_a_kerb_rises_along_its_ramp_and_stays() -> None:
    kerb = StepRoad(amplitude_m=0.05, ramp_length_m=0.3, speed_m_s=10.0, start_time_s=1.0)
    assert kerb.ramp_duration_s == pytest.approx(0.03)
    assert kerb.height_m(0.999) == 0.0
    assert kerb.velocity_m_s(0.999) == 0.0
    assert kerb.height_m(1.015) == pytest.approx(0.025)  # half way up the ramp
    # peak slope a/2 * pi / T at the middle of the ramp
    assert kerb.velocity_m_s(1.015) == pytest.approx(0.025 * math.pi / 0.03)
    for t_s in (1.03, 2.0, 100.0):
        assert kerb.height_m(t_s) == pytest.approx(0.05)
        assert kerb.velocity_m_s(t_s) == 0.0


def test_a_table_top_hump_returns_after_its_plateau() -> None:
    hump = StepRoad(amplitude_m=0.07, ramp_length_m=1.0, speed_m_s=8.0, start_time_s=0.5,
                    plateau_length_m=4.0)
    ramp_s, level_s = 1.0 / 8.0, 4.0 / 8.0
    assert hump.height_m(0.5 + ramp_s + 0.5 * level_s) == pytest.approx(0.07)
    down_middle_s = 0.5 + ramp_s + level_s + 0.5 * ramp_s
    assert hump.height_m(down_middle_s) == pytest.approx(0.035)
    assert hump.velocity_m_s(down_middle_s) == pytest.approx(-0.035 * math.pi / ramp_s)
    assert hump.height_m(0.5 + 2 * ramp_s + level_s + 1e-9) == 0.0
    assert hump.height_m(10.0) == 0.0


@pytest.mark.parametrize("plateau_m", [None, 0.7])
def test_step_velocity_is_the_derivative_and_the_height_is_continuous(
    plateau_m: float | None,
) -> None:
    road = StepRoad(amplitude_m=-0.06, ramp_length_m=0.15, speed_m_s=15.0, start_time_s=0.2,
                    plateau_length_m=plateau_m)
    h = 1e-7
    times = np.linspace(0.0, 0.4, 4001)
    heights = np.array([road.height_m(t) for t in times])
    peak_slope_m_s = 0.5 * 0.06 * math.pi / road.ramp_duration_s
    assert np.max(np.abs(np.diff(heights))) <= peak_slope_m_s * 1e-4 * 1.001  # no jump
    for t_s in times[1:-1:37]:
        numeric = (road.height_m(t_s + h) - road.height_m(t_s - h)) / (2.0 * h)
        assert road.velocity_m_s(t_s) == pytest.approx(numeric, rel=1e-5, abs=1e-7)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"ramp_length_m": 0.0}, "ramp length"),
        ({"speed_m_s": 0.0}, "vehicle speed"),
        ({"start_time_s": -1.0}, "start time"),
        ({"amplitude_m": math.inf}, "step height"),
        ({"plateau_length_m": 0.0}, "plateau length"),
    ],
)
def test_step_rejects_bad_fields(kwargs: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        StepRoad(**kwargs)


def test_a_scenario_file_describes_a_step_road() -> None:
    road = {"kind": "step", "amplitude_m": -0.08, "ramp_length_m": 0.2, "speed_m_s": 5.0,
            "plateau_length_m": 3.0}
    changes = plant_fields_from_toml({"road": road}, PlantScenario("s"), 5.0, "s.toml")
    assert changes["road"] == StepRoad(amplitude_m=-0.08, ramp_length_m=0.2, speed_m_s=5.0,
                                       start_time_s=1.0, plateau_length_m=3.0)
    kerb = plant_fields_from_toml({"road": {"kind": "step"}}, PlantScenario("s"), 5.0, "s.toml")
    assert kerb["road"].plateau_length_m is None  # without a plateau the new level stays
    bad = {"road": {"kind": "step", "ramp_length_m": 0}}
    with pytest.raises(ConfigError, match=r"road.ramp_length_m = 0: allowed: >= 0.01 and <= 100"):
        plant_fields_from_toml(bad, PlantScenario("s"), 5.0, "s.toml")


def _spatial_psd(road: Iso8608Road, length_m: float, step_m: float) -> tuple[np.ndarray, ...]:
    """Welch PSD over space of ``road`` sampled through its public ``height_m``."""
    positions = np.arange(0.0, length_m, step_m)
    heights = np.array([road.height_m(x / road.speed_m_s) for x in positions])
    return signal.welch(heights, fs=1.0 / step_m, nperseg=round(100.0 / step_m))


def test_iso8608_psd_matches_the_class_in_the_band() -> None:
    # 2 km of class C road, Welch segments of 100 m (resolution 0.01 cycles/m, ~39 averages).
    road = Iso8608Road("C", speed_m_s=20.0, duration_s=100.0, seed=3)
    frequency, psd = _spatial_psd(road, 2000.0, 0.05)
    band = (frequency >= 0.011) & (frequency <= 2.83)
    target = np.array([iso8608_displacement_psd_m3("C", n) for n in frequency[band]])
    ratio = psd[band] / target
    # Straight line in log-log: slope -2 and G_d(n0) = 256e-6 m^3 within 10 %.
    slope, intercept = np.polyfit(np.log(frequency[band] / 0.1), np.log(psd[band]), 1)
    assert slope == pytest.approx(-2.0, abs=0.05)
    assert math.exp(intercept) == pytest.approx(256e-6, rel=0.10)
    # Every octave band from 0.022 cycles/m up averages within 20 % of the standard's PSD
    # (the estimate, not the road, limits this: the amplitudes are exact).
    edges = 0.022 * 2.0 ** np.arange(8)
    for low, high in itertools.pairwise(edges):
        inside = (frequency[band] >= low) & (frequency[band] < high)
        assert np.mean(ratio[inside]) == pytest.approx(1.0, abs=0.20), (low, high)
    # Nothing outside the band: above 2.83 cycles/m the PSD is orders of magnitude lower.
    above = frequency > 3.5
    assert np.max(psd[above]) < 1e-3 * iso8608_displacement_psd_m3("C", 3.5)


def test_iso8608_is_reproducible_and_seeded() -> None:
    times = np.linspace(0.0, 9.9, 50)
    road, twin, other_road = (Iso8608Road("B", seed=seed) for seed in (7, 7, 8))
    first = [road.height_m(t) for t in times]
    again = [twin.height_m(t) for t in times]
    other = [other_road.height_m(t) for t in times]
    assert first == again
    assert Iso8608Road("B", seed=7) == Iso8608Road("B", seed=7)
    assert max(abs(a - b) for a, b in zip(first, other, strict=True)) > 1e-4


def test_iso8608_class_ordering_doubles_the_rms() -> None:
    # Same seed, same phases: amplitudes scale with sqrt(G_d(n0)), a factor 2 per class.
    times = np.arange(0.0, 10.0, 1e-3)
    deviations = []
    for road_class in ISO_8608_CLASS_PSD_M3:
        road = Iso8608Road(road_class, speed_m_s=20.0, duration_s=10.0, seed=1)
        deviations.append(float(np.std([road.height_m(t) for t in times])))
    for lower, higher in itertools.pairwise(deviations):
        assert higher == pytest.approx(2.0 * lower, rel=1e-9)
    # Class C at 20 m/s over 200 m: a few cm of roughness.
    assert 0.005 < deviations[2] < 0.03


def test_iso8608_height_and_velocity_are_consistent_and_exact() -> None:
    road = Iso8608Road("D", speed_m_s=25.0, duration_s=4.0, seed=2)
    assert road.height_m(0.0) == 0.0
    frequencies, amplitudes, phases = road.components()
    times = np.random.default_rng(0).uniform(0.0, 4.0, 40)
    argument = 2.0 * math.pi * np.outer(road.speed_m_s * times, frequencies) + phases
    exact_height = np.cos(argument) @ amplitudes - np.sum(amplitudes * np.cos(phases))
    exact_velocity = -np.sin(argument) @ (amplitudes * 2.0 * math.pi * frequencies * 25.0)
    # Cubic Hermite bounds per wave, summed: A (w h)^4 / 384 and A w (w h)^3 / (72 sqrt 3).
    omega = 2.0 * math.pi * frequencies * 25.0
    wh = omega * road.grid_step_s
    height_bound = float(np.sum(amplitudes * wh**4) / 384.0)
    velocity_bound = float(np.sum(amplitudes * omega * wh**3) / (72.0 * math.sqrt(3.0)))
    assert height_bound < 5e-5 * float(np.sqrt(0.5 * np.sum(amplitudes**2)))  # vs the RMS
    h = 1e-7
    for t_s, z, v in zip(times, exact_height, exact_velocity, strict=True):
        assert road.height_m(t_s) == pytest.approx(z, abs=height_bound)
        assert road.velocity_m_s(t_s) == pytest.approx(v, abs=velocity_bound)
        numeric = (road.height_m(t_s + h) - road.height_m(t_s - h)) / (2.0 * h)
        assert road.velocity_m_s(t_s) == pytest.approx(numeric, rel=1e-6, abs=1e-6)
    # Periodic beyond the generated period (also before t = 0).
    assert road.height_m(1.3 + road.period_s) == pytest.approx(road.height_m(1.3), abs=1e-12)
    assert road.height_m(-0.2) == pytest.approx(road.height_m(road.period_s - 0.2), abs=1e-12)


def test_iso8608_short_run_keeps_the_lowest_waves() -> None:
    road = Iso8608Road("A", speed_m_s=5.0, duration_s=2.0, seed=0)
    assert road.period_s == pytest.approx(1.0 / (5.0 * 0.011))
    frequencies, _, _ = road.components()
    assert frequencies[0] == pytest.approx(0.011, rel=0.01)
    assert frequencies[-1] <= 2.83


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"road_class": "F"}, "road class"),
        ({"speed_m_s": 0.0}, "vehicle speed"),
        ({"duration_s": -1.0}, "duration"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"lowest_spatial_frequency_cycles_m": 3.0}, "spatial band"),
    ],
)
def test_iso8608_rejects_bad_fields(kwargs: dict, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        Iso8608Road(**kwargs)
