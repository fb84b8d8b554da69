"""The sprung mass identified from heights and pressure (simulated time, the wire's resolution)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.signal import butter, sosfilt, sosfilt_zi

from pneusus_hil.can.codec import Codec
from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.mass import MassIdentificationSettings, MassIdentifier
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.hil_reference import run_hil_reference
from pneusus_hil.suite.definition import RoadCase, iso8608_case, paper_cases

RATE_HZ = 500.0
NOMINAL = NominalModel()


def _case(road: RoadCase, mass_kg: float) -> RoadCase:
    spec = dict(road.spec)
    spec["mass"] = {"kind": "constant", "value_kg": mass_kg}
    return RoadCase(f"{road.name}-{mass_kg:g}kg", road.group, spec)


def _identified(case: RoadCase, controller: str = "passive",
                settings: MassIdentificationSettings | None = None) -> MassIdentifier:
    """Run ``case`` on the true states and feed 10 um heights and 24 Pa pressure to an
    identifier; returns it at the end."""
    scenario = case.scenario()
    series = run_closed_loop(
        scenario, make_controller(controller, scenario.controller, RATE_HZ), RATE_HZ).series
    identifier = MassIdentifier(
        settings or MassIdentificationSettings(), NOMINAL.sprung_mass_kg,
        NOMINAL.suspension_stiffness_n_m, NOMINAL.suspension_damping_n_s_m,
        NOMINAL.bellow_area_m2, 1.0 / RATE_HZ)
    for body, wheel, pressure in zip(series["body_height_m"], series["wheel_height_m"],
                                     series["bellow_pressure_pa"], strict=True):
        identifier.update(round(body / 1e-5) * 1e-5, round(wheel / 1e-5) * 1e-5,
                          round(pressure / 24.0) * 24.0)
    return identifier


@pytest.mark.parametrize(("mass_kg", "controller", "tolerance"),
                         [(400.0, "passive", 0.07), (700.0, "proposed_road", 0.08),
                          (550.0, "lqr", 0.07)])
def test_the_mass_is_found_on_a_rough_road(mass_kg: float, controller: str,
                                           tolerance: float) -> None:
    """ISO 8608 class B at 20 m/s, 10 s: within 7 % and k_a near the paper plant's 3000 N/m
    (measured: 400 kg passive 403 kg / 2986 N/m, 550 kg under LQR 549 kg), 8 % under
    proposed_road, which holds the body stiller and so excites the fit less: 700 kg found as
    649.5 kg (652 kg before its velocity error's rate came from the design model, which made
    the body stiller still: on the suite's class B roads -32 % instead of -30 % against
    passive)."""
    identifier = _identified(_case(iso8608_case("B", 20.0, 4), mass_kg), controller)
    assert identifier.mass_kg == pytest.approx(mass_kg, rel=tolerance)
    assert identifier.stiffness_n_m == pytest.approx(3000.0, rel=0.25)


@pytest.mark.parametrize("duration_s", [1.0, 2.0])
def test_a_light_car_is_found_in_its_first_seconds(duration_s: float) -> None:
    """300 kg against the nominal 550 on class B at 15 m/s: within 10 % after 1 s and 5 %
    after 2 s (measured 321 and 312 kg; with the 1.5 s wait before the first fit that the
    start's regressors replaced, 550 and 406 kg)."""
    case = _case(iso8608_case("B", 15.0, 9, duration_s=duration_s), 300.0)
    assert _identified(case).mass_kg == pytest.approx(300.0, rel=0.1 if duration_s < 2 else 0.05)


@pytest.mark.parametrize(("duration_s", "controller"),
                         [(1.0, "passive"), (1.0, "proposed"), (2.0, "passive")])
def test_a_displaced_release_is_not_mistaken_for_another_load(duration_s: float,
                                                              controller: str) -> None:
    """The paper scenario's start (5 cm up, 50 kPa, released at t = 0) on a constant 550 kg:
    the start's net force and velocity are fitted as two more unknowns, so its transient is no
    load change (measured 542 / 551 / 548 kg; without those two regressors 275 kg, the lower
    bound, after 1 s and 411 kg after 2 s)."""
    spec = dict(paper_cases()[0].spec)
    spec.update(mass={"kind": "constant", "value_kg": 550.0}, duration_s=duration_s)
    release = RoadCase("release", "paper", spec)
    assert release.scenario().initial_state[0] == pytest.approx(0.05)
    assert _identified(release, controller).mass_kg == pytest.approx(550.0, rel=0.03)


def test_without_excitation_the_nominal_mass_stays() -> None:
    """A 400 kg car at rest on a flat road: nothing moves, so nothing is fitted. (Released
    from the bump scenario's 50 kPa instead, the 15 mm rise is excitation: 493 kg after 5 s;
    the 1.5 s wait before the first fit that the start's regressors replaced had skipped it.)"""
    flat = RoadCase("flat", "flat", {
        "base": "bump", "duration_s": 5.0, "road": {"kind": "flat"},
        "mass": {"kind": "constant", "value_kg": 400.0},
        "initial_state": {"body_height_m": 0.0, "bellow_pressure_pa": 0.0}})
    assert flat.scenario().initial_state == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert _identified(flat).mass_kg == pytest.approx(NOMINAL.sprung_mass_kg, rel=0.01)


def test_switched_off_it_is_the_nominal_mass() -> None:
    identifier = _identified(_case(iso8608_case("B", 20.0, 4), 400.0),
                             settings=MassIdentificationSettings(enabled=False))
    assert identifier.mass_kg == NOMINAL.sprung_mass_kg


def test_the_estimator_table_takes_a_mass_sub_table_and_names_bad_fields() -> None:
    settings = ModelBasedEstimatorSettings.from_table(
        {"mass": {"enabled": False, "forgetting_time_s": 8.0}}, ControllerParameters().nominal)
    assert settings.mass == dataclasses.replace(
        MassIdentificationSettings(), enabled=False, forgetting_time_s=8.0)
    for table, field in (({"mass": {"forgetting_time_s": -1.0}},
                          "estimator.mass.forgetting_time_s"),
                         ({"mass": {"enabled": 1}}, "estimator.mass.enabled"),
                         ({"mass": {"colour": 1}}, "estimator.mass.colour"),
                         ({"mass": 3}, "estimator.mass")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            ModelBasedEstimatorSettings.from_table(table, ControllerParameters().nominal)


def test_the_controllers_are_told_the_mass_the_estimators_model_carries() -> None:
    """Through the daemon's measurement path (``run_hil_reference``, the functions the daemon
    core calls) the controllers' ``sprung_mass_kg`` is the identified mass as the estimator's
    model carries it: None (the nominal mass) until the model has started, the nominal mass
    until the first fit, then smoothly towards the true 400 kg (measured under LQR: 492, 446,
    425, 417 kg at 2, 4, 6, 8 s, at most 0.13 kg a period); switched off, None (the
    controllers' nominal mass), as before."""
    case = _case(iso8608_case("B", 20.0, 4, duration_s=8.0), 400.0)
    scenario = case.scenario()
    codec = Codec.from_dbc()

    def told(estimator: ModelBasedEstimatorSettings | None) -> list[float | None]:
        masses: list[float | None] = []
        run_hil_reference(scenario, "lqr", RATE_HZ, codec, estimator=estimator,
                          observer=lambda t_s, state, m: masses.append(m.sprung_mass_kg))
        return masses

    masses = told(None)
    identified = [mass for mass in masses if mass is not None]
    assert len(identified) > 0.95 * len(masses)  # None only before the model has started
    assert identified[0] == pytest.approx(NOMINAL.sprung_mass_kg)
    assert identified[-1] == pytest.approx(400.0, rel=0.1)
    assert all(200.0 <= mass <= 1100.0 for mass in identified)
    steps = [abs(b - a) for a, b in itertools.pairwise(identified)]
    assert max(steps) < 1.0  # kg a period: a smooth change, no jump at each fit
    switched_off = ModelBasedEstimatorSettings.from_nominal(
        NOMINAL, mass=MassIdentificationSettings(enabled=False))
    assert set(told(switched_off)) == {None}


@pytest.mark.slow
def test_height_noise_does_not_pull_a_resting_car_light() -> None:
    """The physical corner's 0.1 mm height noise, a 550 kg car at rest on a flat road for
    20 s, through the daemon's measurement path: the mass the controllers are told stays
    within 3 % (measured 542 kg). The fit's acceleration is the second difference of the
    band-passed body height; with a second-order band-pass the noise passed it up to the
    Nyquist frequency and biased the fit low (414 kg after 20 s)."""
    resting = RoadCase("resting", "flat", {
        "base": "bump", "duration_s": 20.0, "road": {"kind": "flat"},
        "mass": {"kind": "constant", "value_kg": 550.0},
        "initial_state": {"body_height_m": 0.0, "bellow_pressure_pa": 0.0},
        "plant": {"model": "physical"}})
    masses: list[float | None] = []
    run_hil_reference(resting.scenario(), "proposed_road", RATE_HZ, Codec.from_dbc(),
                      observer=lambda t_s, state, m: masses.append(m.sprung_mass_kg))
    told = [mass for mass in masses if mass is not None]
    assert min(told[len(told) // 2:]) == pytest.approx(550.0, rel=0.03)


@pytest.mark.parametrize("rate_hz", [200.0, 500.0, 1000.0])
def test_sample_by_sample_fit_equals_the_whole_record_filtered_and_fitted_at_once(
        rate_hz: float) -> None:
    """The identifier filters and accumulates each sample as it comes; at every block's end its
    estimate is the weighted least squares of the whole record band-passed at once
    (``sosfilt``), the central differences, the start's regressors and the forgetting weights
    written out here from the module docstring."""
    settings = MassIdentificationSettings()
    dt_s = 1.0 / rate_hz
    area_m2, stiffness_n_m, damping_n_s_m = 0.005, 15000.0, 1500.0
    identifier = MassIdentifier(settings, 550.0, stiffness_n_m, damping_n_s_m, area_m2, dt_s)
    # a 650 kg body on two sines with a pressure of its own: its balance holds exactly
    body_m, body_m_s, samples = 0.0, 0.0, []
    for k in range(round(6.0 / dt_s)):
        t_s = k * dt_s
        wheel_m = 0.01 * math.sin(2 * math.pi * 1.1 * t_s) + 0.004 * math.sin(17.0 * t_s)
        wheel_m_s = 0.022 * math.pi * math.cos(2 * math.pi * 1.1 * t_s) + 0.068 * math.cos(
            17.0 * t_s)
        pressure_pa = 3000.0 * math.sin(2 * math.pi * 0.9 * t_s + 1.0)
        body_m_s += dt_s * (area_m2 * pressure_pa - stiffness_n_m * (body_m - wheel_m)
                            - damping_n_s_m * (body_m_s - wheel_m_s)) / 650.0
        body_m += dt_s * body_m_s
        samples.append((body_m, body_m - wheel_m, pressure_pa))
    record = np.array(samples)
    sos = butter(settings.filter_order, [settings.band_low_hz,
                                         min(settings.band_high_hz, 0.45 * rate_hz)],
                 btype="bandpass", fs=rate_hz, output="sos")
    filtered = sosfilt(sos, record, axis=0,
                       zi=sosfilt_zi(sos)[:, :, np.newaxis] * record[0])[0]
    body, deflection, pressure = filtered.T
    middles = np.arange(1, len(record) - 1)
    acceleration = (body[2:] - 2.0 * body[1:-1] + body[:-2]) / dt_s**2
    rate = (deflection[2:] - deflection[:-2]) / (2.0 * dt_s)
    force = area_m2 * pressure[1:-1] - stiffness_n_m * deflection[1:-1] - damping_n_s_m * rate
    transient = round(10.0 / settings.band_low_hz / dt_s)
    impulse = np.zeros(transient)
    impulse[0] = 1.0
    step_response = np.zeros(len(middles))
    impulse_response = np.zeros(len(middles))
    shown = min(transient, len(middles))
    step_response[:shown] = sosfilt(sos, np.ones(transient))[1:shown + 1]
    impulse_response[:shown] = (sosfilt(sos, impulse) / dt_s)[1:shown + 1]
    regressors = np.vstack([acceleration, deflection[1:-1], step_response, impulse_response])
    settling = round(settings.settling_time_s / dt_s)
    fitted = middles > settling
    forgetting = math.exp(-dt_s / settings.forgetting_time_s)
    window = 1.0 / (1.0 - forgetting)
    prior = np.diag([settings.minimum_acceleration_m_s2**2 * window,
                     settings.minimum_deflection_m**2 * window, 1e-9, 1e-9])
    block, fed, compared = settings.block_periods, 0, 0
    for end in range(block, len(record) + 1, block):  # samples 0 .. end - 1 taken
        for body_sample, deflection_sample, pressure_sample in samples[fed:end]:
            identifier.update(body_sample, body_sample - deflection_sample, pressure_sample)
        fed = end
        taken = (middles <= end - 2) & fitted  # triples whose newest sample is in
        if not taken.any():
            assert identifier.mass_kg == 550.0  # nothing fitted yet: the prior
            continue
        weights = np.where(taken, forgetting ** (end - 2 - middles), 0.0)
        information = (regressors * weights) @ regressors.T + prior
        vector = (regressors * weights) @ force + prior @ np.array([550.0, 0.0, 0.0, 0.0])
        expected_kg = float(np.clip(np.linalg.solve(information, vector)[0], 275.0, 1100.0))
        assert identifier.mass_kg == pytest.approx(expected_kg, rel=1e-9, abs=1e-9)
        compared += 1
    assert compared >= 10 and identifier.mass_kg > 575.0  # it moved towards the true 650 kg
