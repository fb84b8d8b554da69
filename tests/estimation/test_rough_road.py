"""The model-based estimator on rough roads: the ISO 8608 road model, the road levels, the
doubling solvers, the covariance matching that picks the level, the bump onset, the saturated
pressure sensor, the [estimator] fields. Its closed-loop acceptance (the daemon's measurement
path with the road-ready controller) is in ``tests/sim/test_sensor_path_rough.py``.

The open-loop runs drive the plant emulator's quarter car (valve at 0 V, constant 550 kg,
static-equilibrium start) over a road and quantise both heights to 10 um and the pressure to
10 Pa, as the wire does.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from plant_emulator.integrator import rk4_hold, substeps_for
from plant_emulator.model import QuarterCar
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import (
    ISO_8608_CLASS_PSD_M3 as PLANT_CLASS_PSD_M3,
)
from plant_emulator.road import (
    REFERENCE_SPATIAL_FREQUENCY_CYCLES_M as PLANT_N0,
)
from plant_emulator.road import (
    BumpRoad,
    FlatRoad,
    Iso8608Road,
    RoadProfile,
    SineRoad,
    iso8608_displacement_psd_m3,
)
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame
from pneusus_hil.control.parameters import NominalModel
from pneusus_hil.daemon.config import daemon_config_from_mapping
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.estimation.model_design import (
    ISO_8608_CLASS_PSD_M3,
    MODEL_STATES,
    REFERENCE_SPATIAL_FREQUENCY_CYCLES_M,
    ROUGH_HEIGHT,
    ROUGH_VELOCITY,
    ModelBasedEstimatorSettings,
    design_filter,
    discretise,
    iso8608_road_intensity_m2_s,
    prior_covariance,
    road_band_rad_s,
    stationary_covariance,
)

HEIGHT_STEP_M = 1e-5
PRESSURE_STEP_PA = 10.0
RATE_HZ = 500
SPEED_M_S = 20.0


def _wire(value: float, step: float) -> float:
    return round(value / step) * step


@functools.cache
def _open_loop(road: RoadProfile, duration_s: float, rate_hz: int = RATE_HZ,
               initial_pressure_pa: float = 0.0) -> tuple[tuple[float, ...], ...]:
    """(t, z_s, z_s', z_u, z_u', P) of the quarter car at 0 V over ``road``."""
    plant = QuarterCar(PlantParameters(), road, ConstantMass(550.0))
    period_s = 1.0 / rate_hz
    substeps = substeps_for(period_s, 1e-3)
    state = (0.0, 0.0, 0.0, 0.0, initial_pressure_pa)
    rows = []
    for index in range(round(duration_s * rate_hz) + 1):
        t_s = index * period_s
        rows.append((t_s, *state))
        state = rk4_hold(plant.derivative, t_s, state, 0.0, period_s, substeps)
    return tuple(rows)


def _feed(estimator: ModelBasedEstimator, rows, rate_hz: int = RATE_HZ,
          pressure_range_pa: tuple[float, float] = (-math.inf, math.inf)):
    """Feed the wire values of ``rows``; per row (estimate, level, estimated intensity)."""
    low, high = pressure_range_pa
    out = []
    for _, body, _, wheel, _, pressure in rows:
        estimate = estimator.update(
            _wire(body, HEIGHT_STEP_M), _wire(wheel, HEIGHT_STEP_M), 1.0 / rate_hz,
            bellow_pressure_pa=_wire(min(max(pressure, low), high), PRESSURE_STEP_PA))
        out.append((estimate, estimator.road_level, estimator.estimated_road_intensity_m2_s))
    return out


def _velocity_errors(rows, results, skip_s: float) -> tuple[float, float]:
    after = [(row, result) for row, result in zip(rows, results, strict=True)
             if row[0] >= skip_s]
    errors = []
    for true_index, name in ((2, "body_velocity_m_s"), (4, "wheel_velocity_m_s")):
        truth = np.array([row[true_index] for row, _ in after])
        estimate = np.array([getattr(result[0], name) for _, result in after])
        errors.append(math.sqrt(np.mean((estimate - truth) ** 2) / np.mean(truth**2)))
    return errors[0], errors[1]


# --- the road model --------------------------------------------------------------------------


def test_class_table_is_the_plant_emulators() -> None:
    assert ISO_8608_CLASS_PSD_M3 == PLANT_CLASS_PSD_M3
    assert REFERENCE_SPATIAL_FREQUENCY_CYCLES_M == PLANT_N0


@pytest.mark.parametrize("road_class", sorted(ISO_8608_CLASS_PSD_M3))
@pytest.mark.parametrize("speed_m_s", [10.0, 20.0, 30.0])
def test_the_shaping_filter_has_the_iso_displacement_psd_in_its_band(
    road_class: str, speed_m_s: float
) -> None:
    """One-sided PSD of rho = w_h / ((s + w_l)(s + w_h)) w_r, w_r white of two-sided PSD q,
    against ISO 8608's G_d(f / V) / V between the band edges (within 3 % from 8 w_l to
    w_h / 8, where the edges bend it by less than that)."""
    settings = ModelBasedEstimatorSettings(speed_m_s=speed_m_s)
    q = iso8608_road_intensity_m2_s(road_class, speed_m_s)
    low, high = road_band_rad_s(settings)
    for omega in np.geomspace(8.0 * low, high / 8.0, 7):
        shaping = high / ((1j * omega + low) * (1j * omega + high))
        one_sided = 2.0 * q * abs(shaping) ** 2  # m^2/Hz: w_r has 2 q per Hz, one-sided
        frequency_hz = omega / (2.0 * math.pi)
        iso = iso8608_displacement_psd_m3(road_class, frequency_hz / speed_m_s) / speed_m_s
        assert one_sided == pytest.approx(iso, rel=0.03)


def test_road_intensity_formula_and_its_errors() -> None:
    assert iso8608_road_intensity_m2_s("A", 20.0) == pytest.approx(
        2.0 * math.pi**2 * 16e-6 * 0.01 * 20.0)
    assert iso8608_road_intensity_m2_s("C", 20.0) == pytest.approx(
        16.0 * iso8608_road_intensity_m2_s("A", 20.0))
    assert iso8608_road_intensity_m2_s("B", 30.0) == pytest.approx(
        1.5 * iso8608_road_intensity_m2_s("B", 20.0))
    with pytest.raises(ValueError, match="must be one of A, B, C, D, E"):
        iso8608_road_intensity_m2_s("F", 20.0)


def test_levels_are_half_classes_and_a_fixed_class_is_one_of_them() -> None:
    adaptive = ModelBasedEstimatorSettings().road_intensities_m2_s
    assert adaptive[0] == 0.0 and len(adaptive) == 1 + 6 + 8 + 1 + 1
    assert np.allclose(np.diff(np.log2(adaptive[1:])), 1.0)
    for road_class, level in (("A", 7), ("B", 9), ("C", 11), ("D", 13), ("E", 15)):
        assert adaptive[level] == pytest.approx(iso8608_road_intensity_m2_s(road_class, 20.0))
        fixed = ModelBasedEstimatorSettings(road_class=road_class, speed_m_s=25.0)
        assert fixed.road_intensities_m2_s == (0.0, iso8608_road_intensity_m2_s(road_class,
                                                                                 25.0))
        assert fixed.start_level == 1
    assert ModelBasedEstimatorSettings(road_class="smooth").road_intensities_m2_s == (0.0,)
    assert ModelBasedEstimatorSettings().start_level == 0


# --- designs and solvers -------------------------------------------------------------------


@pytest.mark.parametrize("dt_s", [1e-3, 2e-3, 5e-3])
def test_the_doubling_riccati_solution_solves_the_riccati_equation(dt_s: float) -> None:
    """Per level (smooth, lowest, class C, highest; in range and saturated): the prior
    covariance of the design satisfies P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q to
    1e-10 of its size and is positive semi-definite, the filter is stable, and its gain is
    SciPy's (solve_discrete_are, an independent solver) within 1e-3 of the largest entry. Both
    solutions satisfy the equation to about 1e-12; their gains still differ by up to 3e-5 in
    poorly excited directions, so an element-wise comparison would test the conditioning."""
    settings = ModelBasedEstimatorSettings()
    discrete = discretise(settings, dt_s)
    intensities = settings.road_intensities_m2_s
    every = np.vstack([discrete.filtered_output, discrete.raw_output])
    for intensity in (0.0, intensities[1], intensities[11], intensities[-1]):
        for saturated in (False, True):
            design = design_filter(settings, dt_s, intensity, False, saturated, discrete)
            noise = (0.0 if saturated else settings.body_disturbance_rate_psd_m2_s5) \
                * discrete.noise["disturbance"] + settings.road_jerk_psd_m2_s5 \
                * discrete.noise["jerk"] + intensity * discrete.noise["road"]
            if saturated:
                noise = noise + settings.saturated_force_rate_psd_n2_s * discrete.noise["force"]
            used = np.flatnonzero(np.abs(design.gain).sum(axis=0))
            states = np.flatnonzero(np.abs(design.gain).sum(axis=1))
            output = every[np.ix_(used, states)]
            variance = np.diag([_design_variance(settings, int(k), intensity) for k in used])
            sub = np.ix_(states, states)
            transition = discrete.transition[sub]
            process = noise[sub] + 1e-30 * np.eye(len(states))
            ours = prior_covariance(transition, output, process, variance)
            innovation = output @ ours @ output.T + variance
            riccati = (transition @ ours @ transition.T + process - transition @ ours
                       @ output.T @ np.linalg.solve(innovation, output @ ours @ transition.T))
            assert np.abs(riccati - ours).max() <= 1e-10 * np.abs(ours).max()
            assert min(np.linalg.eigvalsh(ours)) >= -1e-12 * np.abs(ours).max()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                reference = solve_discrete_are(transition.T, output.T, process, variance)
            gain = reference @ output.T @ np.linalg.inv(output @ reference @ output.T + variance)
            np.testing.assert_allclose(design.gain[np.ix_(states, used)], gain, rtol=0.0,
                                       atol=1e-3 * np.abs(gain).max())
            assert design.spectral_radius < 1.0


def _design_variance(settings: ModelBasedEstimatorSettings, column: int,
                     intensity: float) -> float:
    if column == 0:
        return settings.body_filtered_height_variance_m2
    if column == 1:
        return settings.wheel_filtered_height_variance_m2
    if column == 2:
        return settings.measurement_variance_m2 + settings.saturated_body_height_variance_m2
    assert intensity > 0.0
    return settings.measurement_variance_m2 + settings.rough_wheel_height_variance_m2


def test_the_smooth_level_leaves_the_rough_road_alone_and_a_rough_level_uses_the_raw_wheel(
) -> None:
    settings = ModelBasedEstimatorSettings()
    smooth = design_filter(settings, 2e-3)
    rough = design_filter(settings, 2e-3, settings.road_intensities_m2_s[11])
    assert not np.any(smooth.gain[[ROUGH_HEIGHT, ROUGH_VELOCITY]])
    assert not np.any(smooth.gain[:, 2:])  # filtered heights only
    assert np.any(rough.gain[:, 3]) and not np.any(rough.gain[:, 1:3])  # raw wheel, lagged body
    assert smooth.acquisition_gains and not design_filter(
        settings, 2e-3, settings.road_intensities_m2_s[11], acquisition=False).acquisition_gains


def test_the_smith_doubling_is_the_lyapunov_solution() -> None:
    generator = np.random.default_rng(3)
    transition = generator.normal(size=(9, 9))
    transition *= 0.97 / max(abs(np.linalg.eigvals(transition)))
    noise = generator.normal(size=(9, 9))
    noise = noise @ noise.T
    np.testing.assert_allclose(stationary_covariance(transition, noise),
                               solve_discrete_lyapunov(transition, noise), rtol=1e-8)


@pytest.mark.parametrize("dt_s", [1e-3, 2e-3, 5e-3])
def test_sensitivity_is_the_lyapunov_solution_of_the_smooth_error_dynamics(dt_s: float) -> None:
    settings = ModelBasedEstimatorSettings()
    discrete = discretise(settings, dt_s)
    design = design_filter(settings, dt_s, discretisation=discrete)
    every = np.vstack([discrete.filtered_output, discrete.raw_output])
    closed = discrete.transition @ (np.eye(len(every.T)) - design.gain @ every)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        reference = solve_discrete_lyapunov(closed, discrete.noise["road"])
    assert design.wheel_innovation_sensitivity_s == pytest.approx(reference[2, 2], rel=1e-6)
    assert math.isnan(design_filter(settings, dt_s, 1e-3).wheel_innovation_sensitivity_s)


def test_prepare_designs_every_level_before_the_first_sample() -> None:
    estimator = ModelBasedEstimator()
    estimator.prepare(2e-3)
    assert len(estimator._designs) == 1
    for level, intensity in enumerate(estimator.settings.road_intensities_m2_s):
        assert estimator.design(2e-3, level).road_intensity_m2_s == intensity
    estimator.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
    estimator.update(0.0, 0.0, 2e-3, bellow_pressure_pa=0.0)
    assert len(estimator._designs) == 1


# --- adaptation ----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("road_class", "speed_m_s", "level"),
                         [("A", 10.0, 6), ("B", 20.0, 9), ("C", 20.0, 11), ("D", 30.0, 14)])
def test_the_estimated_intensity_is_the_roads_and_the_level_its_class(
    road_class: str, speed_m_s: float, level: int
) -> None:
    """Covariance matching on the smooth level's wheel prediction error recovers the road's
    q (median after 2 s within 25 %; measured 0.93-1.02x), so the filter runs at the road's
    level (within one level 90 % of the time) and the wheel velocity error is a few percent,
    where the smooth-road filter alone had more than half."""
    road = Iso8608Road(road_class, speed_m_s, duration_s=6.0, seed=1)
    rows = _open_loop(road, 6.0)
    results = _feed(ModelBasedEstimator(), rows)
    after = [result for row, result in zip(rows, results, strict=True) if row[0] >= 2.0]
    q = iso8608_road_intensity_m2_s(road_class, speed_m_s)
    assert float(np.median([r[2] for r in after])) == pytest.approx(q, rel=0.25)
    near = np.mean([abs(r[1] - level) <= 1 for r in after])
    assert near >= 0.9
    body, wheel = _velocity_errors(rows, results, 0.5)
    smooth = _feed(ModelBasedEstimator(ModelBasedEstimatorSettings(road_class="smooth")), rows)
    _, smooth_wheel = _velocity_errors(rows, smooth, 0.5)
    assert wheel <= 0.1 and body <= 0.1
    assert smooth_wheel > 0.5


@pytest.mark.slow
def test_the_paper_road_stays_on_the_smooth_level() -> None:
    """The paper's 2 cm 1 Hz sine road: the estimated intensity stays far below the lowest
    level (measured 1/1000 of class A at 20 m/s)."""
    rows = _open_loop(SineRoad(0.02, 1.0), 6.0)
    results = _feed(ModelBasedEstimator(), rows)
    assert all(level == 0 for _, level, _ in results)
    lowest = ModelBasedEstimatorSettings().road_intensities_m2_s[1]
    assert max(q for _, _, q in results) < 0.2 * lowest


@pytest.mark.slow
def test_a_bump_on_a_flat_road_leaves_the_smooth_level_at_once_and_returns() -> None:
    """The 5 ms onset average takes the level off the smooth road 20 ms into the bump
    (measured; the same on 2 cm x 5 m at 20 m/s and 8 cm x 5 m at 10 m/s); with the onset
    rule off, the 0.2 s average alone takes 32 ms."""
    road = BumpRoad(amplitude_m=0.05, length_m=2.0, speed_m_s=5.0, start_time_s=1.0)
    rows = _open_loop(road, 5.0)

    def first_rough_s(settings: ModelBasedEstimatorSettings) -> tuple[float, list[int]]:
        results = _feed(ModelBasedEstimator(settings), rows)
        levels = [level for _, level, _ in results]
        first = next(row[0] for row, level in zip(rows, levels, strict=True) if level > 0)
        return first - road.start_time_s, levels

    delay_s, levels = first_rough_s(ModelBasedEstimatorSettings())
    assert 0.0 < delay_s <= 0.025
    assert max(levels) >= 5  # class A at 5 m/s or rougher while on the bump
    assert levels[-1] == 0  # back on the smooth road
    slow_s, _ = first_rough_s(ModelBasedEstimatorSettings(road_onset_ratio=1e6))
    assert slow_s >= delay_s + 0.008


@pytest.mark.slow
def test_restart_forgets_the_road_level() -> None:
    rows = _open_loop(Iso8608Road("C", SPEED_M_S, duration_s=2.0, seed=2), 2.0)
    estimator = ModelBasedEstimator()
    _feed(estimator, rows)
    assert estimator.road_level > 0 and estimator.estimated_road_intensity_m2_s > 0.0
    estimator.restart()
    assert estimator.road_level == 0 and estimator.estimated_road_intensity_m2_s == 0.0
    fixed = ModelBasedEstimator(ModelBasedEstimatorSettings(road_class="C"))
    _feed(fixed, rows[:300])
    assert fixed.road_level == 1 and fixed.estimated_road_intensity_m2_s == 0.0


def test_flat_road_quantisation_alone_keeps_the_smooth_level() -> None:
    rows = _open_loop(FlatRoad(), 1.0)
    results = _feed(ModelBasedEstimator(), rows)
    assert all(level == 0 for _, level, _ in results)


# --- the saturated pressure sensor ---------------------------------------------------------


@pytest.mark.slow
def test_a_saturated_pressure_sensor_is_a_bound_and_the_rest_of_the_force_is_estimated() -> None:
    """The bellow starts at -1e5 Pa (gauge) at 0 V and sinks to -1.5e5 Pa; a sensor that
    clips at -0.5e5 Pa hides 235-475 N (in the plant model a bellow far below -2e5 Pa at 0 V
    diverges, so the range is scaled down). Saturated from the start, the estimator has not
    identified k_a, so the force it cannot explain is that one plus the pneumatic spring's
    -k_a (z_s - z_u): with the saturated gains it finds it (within 15 % at the end; measured
    11 %) and the body velocity error stays several times smaller than when the clipped value
    is taken for the whole force (the sensor's range configured wider than it is)."""
    rows = _open_loop(SineRoad(0.01, 1.5), 3.0, initial_pressure_pa=-1e5)
    clip = (-5e4, 4e5)
    assert all(row[5] < clip[0] for row in rows)  # the whole run is beyond the range
    estimator = ModelBasedEstimator(ModelBasedEstimatorSettings(pressure_sensor_minimum_pa=clip[0]))
    results = _feed(estimator, rows, pressure_range_pa=clip)
    _, body_m, _, wheel_m, _, pressure_pa = rows[-1]
    missing_n = NominalModel().bellow_area_m2 * (pressure_pa - clip[0])
    missing_n -= PlantParameters().pneumatic_stiffness_n_m * (body_m - wheel_m)
    assert estimator.stiffness_n_m == 0.0
    assert estimator.excess_bellow_force_n == pytest.approx(missing_n, rel=0.15)
    body, _ = _velocity_errors(rows, results, 0.5)
    unaware = ModelBasedEstimator(ModelBasedEstimatorSettings(pressure_sensor_minimum_pa=-1e7))
    unaware_body, _ = _velocity_errors(rows, _feed(unaware, rows, pressure_range_pa=clip), 0.5)
    assert unaware.excess_bellow_force_n == 0.0
    assert body < 0.3 * unaware_body


def test_in_range_the_excess_force_is_zero() -> None:
    rows = _open_loop(SineRoad(0.02, 1.0), 0.5)
    estimator = ModelBasedEstimator()
    _feed(estimator, rows)
    assert estimator.excess_bellow_force_n == 0.0


def test_the_sensor_range_defaults_are_the_dbcs() -> None:
    low, high = Codec.from_dbc().limits(SensorFrame, "bellow_pressure_pa")
    settings = ModelBasedEstimatorSettings()
    assert (settings.pressure_sensor_minimum_pa, settings.pressure_sensor_maximum_pa) == (
        low, high)


# --- settings ------------------------------------------------------------------------------


def test_estimator_table_sets_the_road_model() -> None:
    settings = ModelBasedEstimatorSettings.from_table(
        {"road_class": "D", "speed_m_s": 30, "road_adaptation_time_s": 0.5,
         "road_levels_below_class_a": 2}, NominalModel())
    assert (settings.road_class, settings.speed_m_s, settings.road_adaptation_time_s) == (
        "D", 30.0, 0.5)
    assert settings.road_levels_below_class_a == 2
    config = daemon_config_from_mapping({"estimator": {"road_class": "smooth"}})
    assert config.estimator.road_class == "smooth"
    assert config.estimator.sprung_mass_kg == NominalModel().sprung_mass_kg


@pytest.mark.parametrize(
    ("values", "field", "allowed"),
    [
        ({"road_class": "F"}, "estimator.road_class", "adaptive, smooth, A, B, C, D, E"),
        ({"road_class": 3}, "estimator.road_class", "adaptive"),
        ({"speed_m_s": 0.1}, "estimator.speed_m_s", ">= 0.5"),
        ({"road_levels_above_class_e": 1.5}, "estimator.road_levels_above_class_e", "integer"),
        ({"road_onset_ratio": 0.5}, "estimator.road_onset_ratio", ">= 1"),
        ({"road_speed": 20}, "estimator.road_speed", "unknown field"),
        ({"road_lowest_spatial_frequency_cycles_m": 5.0}, "estimator", "lowest < highest"),
        ({"pressure_sensor_minimum_pa": 0.0}, "estimator", "must enclose 0"),
    ],
)
def test_bad_road_fields_name_the_field(values: dict, field: str, allowed: str) -> None:
    with pytest.raises(ConfigError) as raised:
        ModelBasedEstimatorSettings.from_table(values, NominalModel(), source="ecu.toml")
    assert raised.value.field == field
    assert allowed in str(raised.value)


def test_settings_reject_an_unknown_road_class() -> None:
    with pytest.raises(ValueError, match="road_class must be one of"):
        ModelBasedEstimatorSettings(road_class="rough")
    assert dataclasses.replace(ModelBasedEstimatorSettings(), road_class="E").start_level == 1
    assert MODEL_STATES == 11


def test_configured_height_noise_is_not_taken_for_road() -> None:
    """White noise on both heights of a car at rest, ``height_noise_m`` configured: the
    covariance matching subtracts what the noise adds to the smooth filter's prediction error,
    its own response to the noise included (``noise_sensitivity``, 1.7 at 500 Hz). Subtracting
    the noise's variance alone (as before) sent the filter to rough levels, where the raw wheel
    height passes the noise to the controller. Measured smooth share, seeds 5 and 6: 0.1 mm
    96 % (38-55 % before), 0.3 mm 42-48 % (0 %: the 0.2 s average's own fluctuation is then
    as large as a class A road's share of the error)."""
    import random

    from pneusus_hil.estimation.model_based import ModelBasedEstimator

    def smooth_share(noise_m: float, sensitivity: float | None) -> float:
        estimator = ModelBasedEstimator(ModelBasedEstimatorSettings(height_noise_m=noise_m))
        estimator.prepare(2e-3)
        if sensitivity is not None:
            estimator._tables(2e-3).noise_sensitivity = sensitivity
        noise = random.Random(5)
        levels = []
        for _ in range(2500):
            estimator.update(noise.gauss(0.0, noise_m), noise.gauss(0.0, noise_m), 2e-3, 0.0)
            levels.append(estimator.road_level)
        return sum(level == 0 for level in levels[500:]) / len(levels[500:])

    assert smooth_share(1e-4, None) > 0.9
    assert smooth_share(1e-4, 1.0) < 0.6  # the noise's variance alone
    assert smooth_share(3e-4, None) > 0.3
    assert smooth_share(3e-4, 1.0) < 0.05
