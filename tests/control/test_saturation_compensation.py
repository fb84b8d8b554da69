"""proposed_road's auxiliary system for the valve's bound (``saturation_compensation``).

xi3' = -c3 xi3 + g3 sat(u_applied - N(zeta) w, du_max) in x5's units (m/s^2), forward Euler with the
step's own values; z3 = x5 - x3c - xi3 and omega2 takes xi3. Off, the law is the one before
(``tests/sim/test_results_unchanged.py`` holds both runs). The suite-level claim it was made for
is here too: proposed_road never rides worse than passive on a road of the built-in suite at
500 Hz (before it: +2.8 % and +1.5 % on the 2 cm and 5 cm x 2 m bumps at 20 m/s), and the two
road-ready criteria it still misses are strict xfails naming the measured numbers.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.suite.definition import builtin_suite
from pneusus_hil.suite.runner import SuiteJob, run_job

RATE_HZ = 500.0
COMFORT = "rms_acceleration_iso_wk_m_s2"


def _parameters(**road: object) -> ControllerParameters:
    parameters = ControllerParameters()
    return dataclasses.replace(
        parameters, proposed_road=dataclasses.replace(parameters.proposed_road, **road))


def _measurement(body_height_m: float, wheel_velocity_m_s: float = 0.0) -> Measurement:
    return Measurement(body_height_m=body_height_m, body_velocity_m_s=0.0, wheel_height_m=0.0,
                       wheel_velocity_m_s=wheel_velocity_m_s, bellow_pressure_pa=0.0)


@pytest.mark.parametrize("limit_v", [20.0, 1e6])
def test_the_auxiliary_state_integrates_what_the_bound_took(limit_v: float) -> None:
    controller = make_controller(
        "proposed_road", _parameters(saturation_compensation_excess_limit_v=limit_v), RATE_HZ)
    dt_s = 1.0 / RATE_HZ
    nominal = controller.parameters.nominal
    # a wheel rising at 1 m/s under a body at rest: the law asks far more than 10 V of venting
    first = controller.step(0.0, _measurement(0.0, 1.0))
    assert first.signals["compensation_3_m_s2"] == 0.0  # starts at 0
    unsaturated = first.signals["unsaturated_voltage_v"]
    excess_v = first.valve_voltage_v - unsaturated
    assert abs(unsaturated) > 10.0 and abs(first.valve_voltage_v) == 10.0
    assert abs(excess_v) > 20.0  # so the default limit takes part
    expected = dt_s * nominal.g3(0.0, 0.0) * max(-limit_v, min(limit_v, excess_v))
    second = controller.step(dt_s, _measurement(0.0, 1.0))
    assert second.signals["compensation_3_m_s2"] == pytest.approx(expected, rel=1e-12)
    assert expected * unsaturated < 0.0  # it takes the unreachable part's sign away from z3


def test_it_stays_zero_while_the_valve_is_inside_its_bound() -> None:
    controller = make_controller("proposed_road", _parameters(), RATE_HZ)
    for step in range(200):
        output = controller.step(step / RATE_HZ, _measurement(1e-4))
        assert abs(output.signals["unsaturated_voltage_v"]) < 10.0
        assert output.signals["compensation_3_m_s2"] == 0.0


def test_it_decays_at_its_configured_rate_once_the_valve_is_back_inside() -> None:
    decay_rate_1_s = 40.0
    parameters = _parameters(saturation_compensation_decay_rate_1_s=decay_rate_1_s)
    controller = make_controller("proposed_road", parameters, RATE_HZ)
    dt_s = 1.0 / RATE_HZ
    controller.step(0.0, _measurement(1e-4))
    controller.compensation_3_m_s2 = 1.0  # as after a saturation; the next step is inside
    output = controller.step(dt_s, _measurement(1e-4))
    assert output.signals["compensation_3_m_s2"] == 1.0
    assert abs(output.signals["unsaturated_voltage_v"]) < 10.0
    assert controller.compensation_3_m_s2 == pytest.approx(
        1.0 - dt_s * decay_rate_1_s + dt_s * controller.parameters.nominal.g3(1e-4, 0.0)
        * (output.valve_voltage_v - output.signals["unsaturated_voltage_v"]), rel=1e-12)


def test_off_has_no_auxiliary_state_and_no_signal() -> None:
    controller = make_controller("proposed_road", _parameters(saturation_compensation="off"),
                                 RATE_HZ)
    output = controller.step(0.0, _measurement(0.0, 1.0))
    controller.step(1.0 / RATE_HZ, _measurement(0.0, 1.0))
    assert "compensation_3_m_s2" not in output.signals
    assert controller.compensation_3_m_s2 == 0.0


def test_a_reset_clears_it() -> None:
    controller = make_controller("proposed_road", _parameters(), RATE_HZ)
    for step in range(5):
        controller.step(step / RATE_HZ, _measurement(0.0, 1.0))
    assert controller.compensation_3_m_s2 != 0.0
    controller.reset(_measurement(0.0), 0.0)
    assert controller.compensation_3_m_s2 == 0.0


DECAY = "saturation_compensation_decay_rate_1_s"
LIMIT = "saturation_compensation_excess_limit_v"


@pytest.mark.parametrize(("table", "message"), [
    ({"saturation_compensation": "on"}, "auxiliary, off"),
    ({DECAY: 0.0}, DECAY),
    ({DECAY: math.inf}, DECAY),
    ({LIMIT: -1.0}, LIMIT),
])
def test_bad_settings_name_the_field_and_what_is_allowed(table: dict[str, object],
                                                          message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        ControllerParameters.from_table({"proposed_road": table}, "test.toml")


def _suite_changes() -> dict[str, tuple[float, float, float]]:
    """Per road of the built-in suite: proposed_road's Wk change against passive, its max|RSD|
    and passive's (full state, 500 Hz)."""
    changes = {}
    for case in builtin_suite().cases:
        passive = run_job(SuiteJob(case, "passive", RATE_HZ)).kpis
        road = run_job(SuiteJob(case, "proposed_road", RATE_HZ)).kpis
        changes[case.name] = (road[COMFORT] / passive[COMFORT] - 1.0,
                              road["max_abs_rsd_after_skip"], passive["max_abs_rsd_after_skip"])
    return changes


@pytest.fixture(scope="module")
def suite_changes() -> dict[str, tuple[float, float, float]]:
    return _suite_changes()


@pytest.mark.slow
def test_proposed_road_is_never_worse_than_passive_on_the_suite(
    suite_changes: dict[str, tuple[float, float, float]],
) -> None:
    worse = {name: round(100.0 * change, 2) for name, (change, _, _) in suite_changes.items()
             if change > 0.0}
    assert len(suite_changes) == 66 and worse == {}
    # and it still helps where the valve can: the whole suite's mean (-39.0 % measured)
    mean = sum(change for change, _, _ in suite_changes.values()) / len(suite_changes)
    assert mean < -0.35


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "road-ready criterion not met: max|RSD| 1.17 / 1.05 / 1.16 on the 5 cm x 2 m bumps at 10 and "
    "20 m/s and the 5 cm x 5 m one at 20 m/s, 1.11 on ISO C at 30 m/s seed 1, where passive "
    "stays at 0.83-0.92 (README, Road suite)"))
def test_proposed_road_keeps_the_rattle_space_wherever_passive_does(
    suite_changes: dict[str, tuple[float, float, float]],
) -> None:
    outside = {name: round(rsd, 3) for name, (_, rsd, passive) in suite_changes.items()
               if passive < 1.0 <= rsd}
    assert outside == {}


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "road-ready criterion not met by 0.3 points: -74.7 % against passive on the suite's "
    "5 cm x 5 m bump at 10 m/s (static start; the design model has no k_a; README, Road suite)"))
def test_proposed_road_takes_three_quarters_off_the_suites_5_cm_by_5_m_bump(
    suite_changes: dict[str, tuple[float, float, float]],
) -> None:
    assert suite_changes["bump-5cm-5m-10ms"][0] <= -0.75
