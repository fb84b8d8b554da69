"""Road-ready daemon, items 1-2: the daemon's measurement path on rough roads and bumps.

The suite's road cases (10 s ISO 8608 roads and cosine bumps, constant 550 kg, static
equilibrium start) with ``proposed_road`` at 500 Hz through :func:`run_hil_reference` (heights
quantised to 10 um and the pressure to 10 Pa, clipped to the DBC's range, the model-based
estimator with its defaults, the nominal mass, the safety gate), against the same controller
on the true states. Measured with the defaults (Wk sensor / Wk full; RMS velocity error /
RMS true velocity after 0.5 s, body and wheel):

    road                          Wk ratio   body    wheel   (smooth-road filter only)
    ISO C 20 m/s seed 1           0.999      0.9 %   3.1 %   (1.10, 29 %, 147 %)
    ISO B 20 m/s seed 1           0.988      1.9 %   4.6 %   (1.19, 34 %, 134 %)
    bump 5 cm x 2 m at 5 m/s      0.980      3.0 %   1.4 %   (2.17 before)
    bump 8 cm x 2 m at 5 m/s      1.075      4.6 %   1.0 %
    bump 2 cm x 5 m at 20 m/s     0.959      6.7 %   2.5 %

The last column is the estimator before the rough-road model (the smooth level alone); the
bumps' "before" includes the pressure sensor's clipping at -2e5 Pa, which the estimator now
treats as a bound.
"""

from __future__ import annotations

import functools

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.parameters import NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.mass import MassIdentificationSettings
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.suite.definition import RoadCase, bump_case, iso8608_case

pytestmark = pytest.mark.slow  # closed-loop runs of seconds

CONTROLLER = "proposed_road"
RATE_HZ = 500.0
WK = "rms_acceleration_iso_wk_m_s2"
BODY, WHEEL = "body_velocity_estimation_error", "wheel_velocity_estimation_error"

CASES = {
    "iso-C-20": iso8608_case("C", 20.0, 1),
    "iso-B-20": iso8608_case("B", 20.0, 1),
    "bump-5cm-2m-5ms": bump_case(0.05, 2.0, 5.0),
    "bump-8cm-2m-5ms": bump_case(0.08, 2.0, 5.0),
    "bump-2cm-5m-20ms": bump_case(0.02, 5.0, 20.0),
}
_LIGHT = iso8608_case("B", 20.0, 4)
LIGHT_CAR = RoadCase("iso-B-20-400kg", _LIGHT.group,
                     {**_LIGHT.spec, "mass": {"kind": "constant", "value_kg": 400.0}})


@functools.cache
def _sensor(name: str, **changes: object) -> dict[str, float]:
    case: RoadCase = LIGHT_CAR if name == LIGHT_CAR.name else CASES[name]
    scenario = case.scenario()
    settings = ModelBasedEstimatorSettings.from_nominal(NominalModel(), **changes)
    run = run_hil_reference(scenario, CONTROLLER, RATE_HZ, Codec.from_dbc(), estimator=settings)
    assert run.divergence_time_s is None
    kpis = compute_kpis(run.series, kpi_settings_for(scenario), None)
    kpis.update(velocity_estimation_errors(run.series))
    return kpis


@functools.cache
def _full_state(name: str) -> dict[str, float]:
    scenario = CASES[name].scenario()
    run = run_closed_loop(scenario, make_controller(CONTROLLER, scenario.controller, RATE_HZ),
                          RATE_HZ)
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)


def test_class_c_at_20_m_s_velocity_errors() -> None:
    """The issue's bounds: wheel <= 20 %, body <= 5 % (measured 3.1 % and 0.9 %)."""
    sensor = _sensor("iso-C-20")
    assert sensor[WHEEL] <= 0.20
    assert sensor[BODY] <= 0.05


def test_the_smooth_road_filter_alone_fails_there() -> None:
    """So that the bound above is about the rough-road model: the smooth level alone (the
    filter before it) has a wheel error above 100 % on the same road."""
    smooth = _sensor("iso-C-20", road_class="smooth")
    assert smooth[WHEEL] > 1.0 and smooth[BODY] > 0.2


@pytest.mark.parametrize("name", sorted(CASES))
def test_comfort_within_ten_percent_of_the_full_state_run(name: str) -> None:
    sensor, full = _sensor(name), _full_state(name)
    assert sensor[WK] == pytest.approx(full[WK], rel=0.10)


def test_class_b_closes_the_gap_to_full_state() -> None:
    """ISO B at 20 m/s: the sensor path gave -17.6 % against passive where full state gives
    -30 %; now the two are within 3 points (measured -30.4 % and -29.6 %)."""
    scenario = CASES["iso-B-20"].scenario()
    passive = run_closed_loop(scenario, make_controller("passive", scenario.controller, RATE_HZ),
                              RATE_HZ)
    passive_wk = compute_kpis(passive.series, kpi_settings_for(scenario), None)[WK]
    sensor_change = _sensor("iso-B-20")[WK] / passive_wk - 1.0
    full_change = _full_state("iso-B-20")[WK] / passive_wk - 1.0
    assert full_change < -0.25
    assert sensor_change == pytest.approx(full_change, abs=0.03)


def test_the_clipped_pressure_is_treated_as_a_bound() -> None:
    """5 cm x 2 m at 5 m/s: the controller vents the bellow to about -4e5 Pa, the sensor shows
    -2e5 Pa. Taking that for the whole force (a sensor range configured wider than the DBC's)
    gives a body error above 20 % and a Wk 50 % worse than full state (measured 29 %, 2.2x)."""
    unaware = _sensor("bump-5cm-2m-5ms", pressure_sensor_minimum_pa=-1e7)
    aware = _sensor("bump-5cm-2m-5ms")
    assert unaware[BODY] > 0.2 and unaware[WK] > 1.5 * _full_state("bump-5cm-2m-5ms")[WK]
    assert aware[BODY] <= 0.06


def test_a_light_car_keeps_most_of_its_gain_because_the_mass_is_identified() -> None:
    """400 kg on a 550 kg model, ISO B at 20 m/s: the estimator's model with the nominal mass
    left -1.2 % against passive through the sensor path (body-velocity error 38 %), where full
    state gives -31.9 %; with the mass identified -17 % (error 24 %)."""
    scenario = LIGHT_CAR.scenario()
    passive = run_closed_loop(scenario, make_controller("passive", scenario.controller, RATE_HZ),
                              RATE_HZ)
    passive_wk = compute_kpis(passive.series, kpi_settings_for(scenario), None)[WK]
    identified = _sensor(LIGHT_CAR.name)[WK] / passive_wk - 1.0
    nominal = _sensor(LIGHT_CAR.name, mass=MassIdentificationSettings(enabled=False))[WK] / (
        passive_wk) - 1.0
    assert identified < -0.12
    assert nominal > -0.05  # what the identification is for
