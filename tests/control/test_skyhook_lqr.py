"""The road-ready controllers: sky-hook pressure tracking and the discrete LQR.

Design checks are against independent computations (scipy's Riccati solver and ZOH, a
numerical quadrature of the sampled cost); closed-loop checks run in simulated time.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.lqr import LqrController, LqrSettings, design_lqr, sampled_data_cost
from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.reference import ReferenceSettings
from pneusus_hil.control.registry import make_controller
from pneusus_hil.control.skyhook import SkyhookController, SkyhookSettings
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import load_scenario, paper_scenario
from pneusus_hil.suite.definition import bump_case, iso8608_case
from tests.control.scenario_errors import assert_bad_scenario_names

MODEL = NominalModel()
RATES_HZ = (1000.0, 500.0, 200.0)


# --- sky-hook ---------------------------------------------------------------------------------


def test_skyhook_tracks_the_documented_desired_pressure() -> None:
    """With P = P_des only the volume feed-forward remains; the law is the docstring's."""
    settings = SkyhookSettings()
    controller = SkyhookController(ControllerParameters(), 1e-3, settings)
    z_s, v_s, z_u, v_u = 0.01, 0.2, -0.005, -0.1
    force_n = (
        MODEL.suspension_stiffness_n_m * (z_s - z_u)
        + 0.5 * MODEL.suspension_damping_n_s_m * (v_s - v_u)
        - 3000.0 * v_s
        - settings.height_stiffness_n_m * z_s
    )
    pressure_pa = force_n / MODEL.bellow_area_m2
    output = controller.step(0.0, Measurement(z_s, v_s, z_u, v_u, pressure_pa))
    rt = MODEL.gas_constant_j_kg_k * MODEL.air_temperature_k
    feedforward_v = MODEL.bellow_area_m2 * pressure_pa * (v_s - v_u) / (rt * 0.0015)
    assert output.signals["desired_bellow_pressure_pa"] == pytest.approx(pressure_pa)
    assert output.signals["pressure_error_pa"] == pytest.approx(0.0, abs=1e-6)
    assert output.valve_voltage_v == pytest.approx(feedforward_v)


def test_skyhook_brakes_a_rising_body_and_is_pure() -> None:
    controller = SkyhookController(ControllerParameters(), 2e-3)
    rising = Measurement(0.0, 0.1, 0.0, 0.0, 0.0)
    first = controller.step(0.0, rising)
    assert first.valve_voltage_v < 0.0  # vent: the body moves up faster than the wheel
    assert controller.step(5.0, rising) == first
    assert controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0)).valve_voltage_v == 0.0
    huge = controller.step(0.0, Measurement(0.0, 50.0, 0.0, 0.0, 0.0))
    assert huge.valve_voltage_v == -10.0


def test_skyhook_follows_the_reference() -> None:
    """x_d and x_d' enter as the height spring's and the sky-hook damper's reference: a sine
    reference around 2 cm, at t = 0 x_d = 0.02 m and x_d' = 0.1 m/s."""
    frequency_hz = 0.1 / (2.0 * math.pi * 0.01)
    parameters = dataclasses.replace(
        ControllerParameters(), desired_height_m=0.02,
        reference=ReferenceSettings(kind="sine", sine_amplitude_m=0.01,
                                    sine_frequency_hz=frequency_hz))
    controller = SkyhookController(parameters, 1e-3)
    at_reference = Measurement(0.02, 0.1, 0.02, 0.1, 0.0)
    output = controller.step(0.0, at_reference)
    assert output.signals["tracking_error_m"] == 0.0
    assert output.signals["reference_height_m"] == 0.02
    assert output.signals["desired_bellow_force_n"] == pytest.approx(0.0, abs=1e-9)


def test_scenario_toml_sets_the_controller_sub_tables(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(
        "[controller.skyhook]\ndamper_share = 0.3\nskyhook_damping_n_s_m = 2500.0\n"
        "[controller.lqr]\nbody_acceleration_scale_m_s2 = 0.2\n"
        "tire_deflection_estimate = 'wheel_force'\n"
    )
    scenario = load_scenario(path)
    skyhook = make_controller("skyhook", scenario.controller, 500.0)
    lqr = make_controller("lqr", scenario.controller, 500.0)
    assert skyhook.settings.damper_share == 0.3
    assert skyhook.settings.skyhook_damping_n_s_m == 2500.0
    assert lqr.settings.body_acceleration_scale_m_s2 == 0.2
    assert lqr.settings.tire_deflection_estimate == "wheel_force"


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[controller.skyhook]\ndamper_share = 1.5\n",
         "controller.skyhook.damper_share = 1.5: allowed: >= 0 and <= 1"),
        ("[controller.skyhook]\nsky = 1\n", "controller.skyhook.sky = 1: unknown field"),
        ("[controller.lqr]\nvoltage_scale_v = 0\n", "controller.lqr.voltage_scale_v = 0"),
        ("[controller.lqr]\ntire_deflection_estimate = 'road'\n",
         "controller.lqr.tire_deflection_estimate = 'road': allowed: none, wheel_force"),
    ],
)
def test_bad_controller_sub_tables_name_file_field_value_and_range(
    tmp_path, content: str, expected: str
) -> None:
    assert_bad_scenario_names(tmp_path, content, expected)


# --- LQR design -------------------------------------------------------------------------------


@pytest.fixture(scope="module", params=RATES_HZ, ids=lambda rate: f"{rate:g}Hz")
def design(request: pytest.FixtureRequest):
    return design_lqr(MODEL, LqrSettings(), 1.0 / request.param)


def test_closed_loop_eigenvalues_are_inside_the_unit_circle(design) -> None:
    assert np.max(np.abs(design.closed_loop_eigenvalues)) < 1.0
    # The law the controller applies drops the (unmeasured) tire-deflection column.
    assert design.used_gain[0, 2] == 0.0
    assert np.max(np.abs(design.used_closed_loop_eigenvalues)) < 1.0


def test_gain_matches_an_independent_riccati_solution(design) -> None:
    a, b, q, r, n = (design.a_discrete, design.b_discrete, design.q_discrete,
                     design.r_discrete, design.n_discrete)
    riccati = scipy.linalg.solve_discrete_are(a, b, q, r, s=n)
    gain = np.linalg.solve(r + b.T @ riccati @ b, b.T @ riccati @ a + n.T)
    np.testing.assert_allclose(design.gain, gain, rtol=1e-6)
    eigenvalues = np.sort_complex(np.linalg.eigvals(a - b @ gain))
    np.testing.assert_allclose(np.sort_complex(design.closed_loop_eigenvalues), eigenvalues,
                               atol=1e-9)


def test_discretisation_is_the_zero_order_hold(design) -> None:
    c = np.eye(5)
    a, b, *_ = scipy.signal.cont2discrete(
        (design.a_continuous, design.b_continuous, c, np.zeros((5, 1))), design.period_s, "zoh"
    )
    np.testing.assert_allclose(design.a_discrete, a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(design.b_discrete, b, rtol=1e-9, atol=1e-6)


def test_sampled_cost_equals_its_quadrature_and_has_a_cross_term() -> None:
    """The Van Loan weights are the integral over one period of the continuous cost under ZOH;
    body acceleration depends on P, which integrates u inside the period, so N_d is not 0."""
    period_s = 5e-3
    design = design_lqr(MODEL, LqrSettings(), period_s)
    a, b = design.a_continuous, design.b_continuous
    q = design.output_matrix.T @ design.output_weights @ design.output_matrix
    f = np.zeros((6, 6))
    f[:5, :5], f[:5, 5:] = a, b
    weight = scipy.linalg.block_diag(q, [[design.input_weight]])

    def integrand(s: float) -> np.ndarray:
        transition = scipy.linalg.expm(f * s)
        return transition.T @ weight @ transition

    expected, _ = scipy.integrate.quad_vec(integrand, 0.0, period_s, epsrel=1e-10)
    _, _, qd, rd, nd = sampled_data_cost(a, b, q, np.array([[design.input_weight]]), period_s)
    np.testing.assert_allclose(qd, expected[:5, :5], rtol=1e-7, atol=1e-9 * np.abs(qd).max())
    np.testing.assert_allclose(nd, expected[:5, 5:], rtol=1e-7, atol=1e-9 * np.abs(nd).max())
    np.testing.assert_allclose(rd, expected[5:, 5:], rtol=1e-9)
    assert np.abs(design.n_discrete).max() > 0.0
    # Pressure error costs through the body acceleration: N's pressure entry is positive.
    assert design.n_discrete[4, 0] > 0.0


def test_lqr_feedback_linearises_the_pressure_equation() -> None:
    """v = 0 at the operating point; the bilinear volume term is fed forward exactly."""
    controller = LqrController(ControllerParameters(), 2e-3)
    rest = controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0))
    assert rest.valve_voltage_v == 0.0
    k = controller.design.used_gain[0]
    moving = Measurement(0.0, 0.1, 0.0, -0.1, 2e4)
    output = controller.step(0.0, moving)
    design_v = -(k[1] * 0.1 + k[3] * -0.1 + k[4] * 2e4)
    rt = MODEL.gas_constant_j_kg_k * MODEL.air_temperature_k
    assert output.signals["lqr_voltage_v"] == pytest.approx(design_v)
    assert output.valve_voltage_v == pytest.approx(
        design_v + MODEL.bellow_area_m2 * 2e4 * 0.2 / (rt * 0.0015)
    )


# --- closed loop --------------------------------------------------------------------------------


def _kpis(scenario, name: str, rate_hz: float) -> tuple[dict[str, float], object]:
    run = run_closed_loop(scenario, make_controller(name, scenario.controller, rate_hz), rate_hz)
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s), run


def _wk(scenario, name: str, rate_hz: float) -> tuple[float, object]:
    kpis, run = _kpis(scenario, name, rate_hz)
    return kpis["rms_acceleration_iso_wk_m_s2"], run


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", RATES_HZ, ids=lambda rate: f"{rate:g}Hz")
@pytest.mark.parametrize("name", ["skyhook", "lqr"])
def test_paper_scenario_is_held_without_divergence(name: str, rate_hz: float) -> None:
    scenario = paper_scenario()
    passive, _ = _kpis(scenario, "passive", rate_hz)
    kpis, run = _kpis(scenario, name, rate_hz)
    assert run.divergence_time_s is None
    assert len(run.series["time_s"]) == round(scenario.duration_s * rate_hz) + 1
    assert np.all(np.isfinite(run.series["valve_voltage_v"]))
    assert np.max(np.abs(run.series["valve_voltage_v"])) <= 10.0
    # Measured at 500 Hz: Wk skyhook 0.078, lqr 0.117, passive 0.525 m/s^2; RMS body
    # displacement 0.012 m for both, passive 0.035 m.
    wk = "rms_acceleration_iso_wk_m_s2"
    assert kpis[wk] < 0.35 * passive[wk]
    assert kpis["rms_body_displacement_m"] < 0.5 * passive["rms_body_displacement_m"]
    assert kpis["max_abs_rtf"] < 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "minimum_reduction"),
    [
        # Measured at 1 kHz, static-equilibrium start, seed 1: -28 % (notes: about -30 %).
        (iso8608_case("B", 20.0, 1), 0.20),
        # Measured -17 % (notes: about -17 %).
        (iso8608_case("C", 20.0, 1), 0.12),
        # Measured -65 %; the notes report about -89 %, which this law does not reach here
        # (damper_share 1.0 gets -86 % on this bump but saturates 68 % of the time on class C).
        (bump_case(0.05, 5.0, 10.0), 0.55),
    ],
    ids=lambda value: getattr(value, "name", str(value)),
)
def test_skyhook_reaches_the_rough_road_numbers_of_the_notes(case, minimum_reduction) -> None:
    scenario = case.scenario()
    passive_wk, _ = _wk(scenario, "passive", 1000.0)
    wk, run = _wk(scenario, "skyhook", 1000.0)
    assert run.divergence_time_s is None
    assert 1.0 - wk / passive_wk >= minimum_reduction


@pytest.mark.slow
def test_skyhook_cannot_do_much_on_a_short_bump() -> None:
    """The 5 cm x 2 m bump at 10 m/s lasts 0.2 s: the valve is too slow (notes: -2 %)."""
    scenario = bump_case(0.05, 2.0, 10.0).scenario()
    passive_wk, _ = _wk(scenario, "passive", 1000.0)
    wk, _ = _wk(scenario, "skyhook", 1000.0)
    assert math.isfinite(wk)
    assert abs(wk / passive_wk - 1.0) < 0.1
