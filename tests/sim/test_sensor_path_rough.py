"""Road-ready daemon, items 1-2: the daemon's measurement path on rough roads and bumps.

The suite's road cases (10 s ISO 8608 roads and cosine bumps, constant 550 kg, static
equilibrium start) with ``proposed_road`` at 500 Hz through :func:`run_hil_reference` (heights
quantised to 10 um and the pressure to 10 Pa, clipped to the DBC's range, the model-based
estimator with its defaults, the identified mass, the pressure-range guard, the safety gate),
against the same controller on the true states. Measured with the defaults (Wk sensor / Wk
full; RMS velocity error / RMS true velocity after 0.5 s, body and wheel):

    road                          Wk ratio   body    wheel   (smooth-road filter only)
    ISO C 20 m/s seed 1           1.005      0.8 %   3.1 %   (1.10, 29 %, 147 %)
    ISO B 20 m/s seed 1           1.003      1.9 %   4.4 %   (1.19, 34 %, 134 %)
    bump 5 cm x 2 m at 5 m/s      1.087      3.1 %   1.2 %   (2.17 before)
    bump 8 cm x 2 m at 5 m/s      1.003      4.0 %   1.0 %
    bump 2 cm x 5 m at 20 m/s     0.988      6.9 %   2.1 %
    bump 8 cm x 5 m at 10 m/s     0.980      2.5 %   0.9 %

(with the velocity error's rate from the design model; before it, 1.000, 0.982, 1.059, 1.025,
0.977, 1.066.)

The last column is the estimator before the rough-road model (the smooth level alone); the
bumps' "before" includes the pressure sensor's clipping at -2e5 Pa, which the estimator now
treats as a bound. The 5 cm x 2 m bump was 1.165 (8 cm x 5 m: 1.174) while proposed_road
vented the paper plant's bellow below the wire's -204 kPa in full state (to -289 kPa), where
the sensor path, like the daemon, reads a saturated pressure and its range guard stops
venting; its pressure floor (``pressure_floor_pa``, the sensor's range) now keeps the
full-state design out of there too.
"""

from __future__ import annotations

import functools

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame
from pneusus_hil.control.base import keep_pressure_in_band
from pneusus_hil.control.parameters import NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.mass import MassIdentificationSettings
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.sim.closed_loop import FullStateMeasurement, run_closed_loop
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
    "bump-8cm-5m-10ms": bump_case(0.08, 5.0, 10.0),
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


@functools.cache
def _full_state_guarded(name: str) -> dict[str, float]:
    """The full-state run with the command path's pressure-range guard of the sensor path and
    the daemon (0 V where the command would drive a pressure beyond the wire's range further
    out): what the estimator is to be compared with where the paper plant's deviation
    pressure leaves the range the wire can carry."""
    scenario = CASES[name].scenario()
    low_pa, high_pa = Codec.from_dbc().limits(SensorFrame, "bellow_pressure_pa")
    pressure_pa = [0.0]

    class Recording(FullStateMeasurement):
        def measure(self, t_s, state, plant):  # type: ignore[no-untyped-def]
            measurement = super().measure(t_s, state, plant)
            pressure_pa[0] = measurement.bellow_pressure_pa
            return measurement

    run = run_closed_loop(
        scenario, make_controller(CONTROLLER, scenario.controller, RATE_HZ), RATE_HZ,
        Recording(), actuator=lambda v: keep_pressure_in_band(v, pressure_pa[0], low_pa, high_pa),
    )
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)


@pytest.mark.parametrize("name", sorted(CASES))
def test_comfort_within_ten_percent_of_the_full_state_run(name: str) -> None:
    """The issue's band as written."""
    sensor, full = _sensor(name), _full_state(name)
    assert sensor[WK] == pytest.approx(full[WK], rel=0.10)


def test_the_range_guard_has_nothing_left_to_stop_on_the_full_state_run() -> None:
    """proposed_road's own floor is the wire's range, so the command path's range guard leaves
    its full-state run as it is where it vents hardest (the 5 cm x 2 m bump at 5 m/s; before
    the floor the guarded run was 9 % better and the plain one vented to -289 kPa)."""
    name = "bump-5cm-2m-5ms"
    assert _full_state_guarded(name)[WK] == pytest.approx(_full_state(name)[WK], rel=1e-3)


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
    """5 cm x 2 m at 5 m/s: the controller vents the bellow below the sensor's -2.04e5 Pa (to
    -2.5e5 Pa since the sensor path stops venting at a saturated reading, as the daemon does;
    -4e5 Pa before). Taking the clipped value for the whole force (a sensor range configured
    wider than the DBC's) gives a body error five times the aware filter's (measured 16.0 %
    against 3.0 %; Wk 1.24x against 1.17x the full-state run's; before the range guard 29 %
    and 2.2x)."""
    unaware = _sensor("bump-5cm-2m-5ms", pressure_sensor_minimum_pa=-1e7)
    aware = _sensor("bump-5cm-2m-5ms")
    assert aware[BODY] <= 0.06
    assert unaware[BODY] > 3.0 * aware[BODY]
    assert unaware[WK] > aware[WK]


def test_a_light_car_keeps_most_of_its_gain_because_the_mass_is_identified() -> None:
    """400 kg on a 550 kg model, ISO B at 20 m/s, through the sensor path: with the mass
    identified -29.5 % against passive (body-velocity error 14 %), with the estimator's model
    at the nominal mass -22.9 % (error 30 %); full state -31.9 %. Before proposed_road took
    its velocity error's rate from the design model (it differentiated the estimate) the
    nominal mass left -1.2 % (error 38 %) and the identified one -17 % (24 %). Since its
    auxiliary system for the valve's bound (proposed_road, item 17) the law itself copes better
    with the wrong model: identified -31.1 %, nominal -26.8 %, so the identification is worth
    4.3 points of Wk here (it was 6.6); the estimate's body-velocity error is what it fixes."""
    scenario = LIGHT_CAR.scenario()
    passive = run_closed_loop(scenario, make_controller("passive", scenario.controller, RATE_HZ),
                              RATE_HZ)
    passive_wk = compute_kpis(passive.series, kpi_settings_for(scenario), None)[WK]
    identified_run = _sensor(LIGHT_CAR.name)
    nominal_run = _sensor(LIGHT_CAR.name, mass=MassIdentificationSettings(enabled=False))
    identified = identified_run[WK] / passive_wk - 1.0
    nominal = nominal_run[WK] / passive_wk - 1.0
    assert identified < -0.25
    assert identified < nominal - 0.03  # what the identification is for
    assert identified_run[BODY] < 0.6 * nominal_run[BODY]
