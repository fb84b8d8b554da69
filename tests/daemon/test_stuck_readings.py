"""A sensor reading that keeps one value while the corner moves makes the inputs invalid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_emulator.faults import FaultSpec
from pneusus_hil.can.frames import DaemonState
from pneusus_hil.daemon.config import daemon_config_from_mapping
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.daemon.core_settings import STUCK_READING_CAUSE
from pneusus_hil.daemon.stuck_readings import StuckReadingDetector, StuckReadingSettings
from pneusus_hil.errors import ConfigError
from pneusus_hil.faults.bench import BenchSettings, corner_core_settings, run_back_to_back
from pneusus_hil.sim.scenario import iso8608_scenario, paper_scenario

PERIOD_S = 0.002
ON = StuckReadingSettings(body_height_time_s=0.05, wheel_height_time_s=0.05,
                          bellow_pressure_time_s=0.05)
"""Every reading judged after 50 ms."""
BODY_AND_PRESSURE = StuckReadingSettings(body_height_time_s=0.1)
"""The pressure rule of the defaults and the body rule for sensors with noise."""


def _wheel_m(k: int) -> float:
    """A wheel moving 5 mm amplitude at 5 Hz: 16 cm/s at its fastest."""
    return 0.005 * math.sin(2.0 * math.pi * 5.0 * k * PERIOD_S)


def test_a_still_reading_is_stuck_once_another_one_moved_for_the_stuck_time() -> None:
    detector = StuckReadingDetector(ON, PERIOD_S)
    flags = [detector.update(0.001, _wheel_m(k), 1000.0 + k) for k in range(60)]
    first = next(k for k, flag in enumerate(flags) if flag[0])
    assert first == 25  # 25 periods of one value after the first reading
    assert all(flag[0] for flag in flags[first:])
    assert not any(flag[1] or flag[2] for flag in flags)  # the moving ones are not stuck


def test_a_corner_at_rest_is_never_stuck() -> None:
    detector = StuckReadingDetector(ON, PERIOD_S)
    assert not any(True in detector.update(0.001, -0.002, 500.0) for _ in range(1000))


def test_a_still_reading_beside_motion_below_the_threshold_is_not_stuck() -> None:
    # 2.9 mm of wheel travel, and a pressure swing of 20 kPa: no proof of motion
    detector = StuckReadingDetector(ON, PERIOD_S)
    for k in range(1000):
        phase = math.sin(2.0 * math.pi * k / 200)
        assert True not in detector.update(0.0, 0.00145 * phase, 1e4 * phase)


def test_the_flag_clears_as_soon_as_the_reading_moves_again() -> None:
    detector = StuckReadingDetector(ON, PERIOD_S)
    for k in range(40):
        body_stuck = detector.update(0.001, _wheel_m(k), 0.0)[0]
    assert body_stuck
    assert not detector.update(0.00101, _wheel_m(40), 0.0)[0]


def test_a_still_pressure_is_stuck_only_while_the_valve_is_held_open() -> None:
    """Heights are no proof for the pressure (the paper model's deviation pressure keeps still
    beside a moving corner with the valve closed); a valve held at >= 1 V is."""
    closed = StuckReadingDetector(ON, PERIOD_S)
    assert not any(closed.update(0.001 * k, _wheel_m(k), 500.0, 0.0)[2] for k in range(200))
    opened = StuckReadingDetector(ON, PERIOD_S)
    flags = [opened.update(0.0, 0.0, 500.0, 2.0 if k >= 10 else 0.0)[2] for k in range(60)]
    assert flags.index(True) == 34  # the 25th period of one value with the valve at 2 V
    interrupted = StuckReadingDetector(ON, PERIOD_S)
    voltages_v = [2.0] * 20 + [0.5] + [2.0] * 24  # a period below 1 V restarts the count
    assert not any(interrupted.update(0.0, 0.0, 500.0, v)[2] for v in voltages_v)
    assert interrupted.update(0.0, 0.0, 500.0, 2.0)[2]


def test_a_reading_at_its_range_limit_is_left_to_the_range_rules() -> None:
    limits = (-0.3, 0.3, -0.3, 0.3, -2e5, 2e5)
    detector = StuckReadingDetector(ON, PERIOD_S, limits)
    flags = [detector.update(0.001 * k, _wheel_m(k), -2e5, 5.0) for k in range(100)]
    assert not any(flag[2] for flag in flags)


def test_a_time_of_zero_leaves_a_reading_unjudged() -> None:
    off = StuckReadingSettings(body_height_time_s=0.0, bellow_pressure_time_s=0.0)
    detector = StuckReadingDetector(off, PERIOD_S)
    assert not any(True in detector.update(0.0, _wheel_m(k), 0.0, 5.0) for k in range(200))
    pressure_only = StuckReadingDetector(
        StuckReadingSettings(body_height_time_s=0.0, bellow_pressure_time_s=0.05), PERIOD_S)
    flags = [pressure_only.update(0.0, _wheel_m(k), 0.0, 2.0) for k in range(200)]
    assert not any(flag[0] for flag in flags) and flags[-1][2]


def test_the_config_table_is_checked() -> None:
    config = daemon_config_from_mapping({"stuck_readings": {"wheel_height_time_s": 0.1}})
    assert config.stuck_readings.wheel_height_time_s == 0.1
    with pytest.raises(ConfigError, match=r"stuck_readings\.body_height_time_s"):
        daemon_config_from_mapping({"stuck_readings": {"body_height_time_s": -1.0}})
    with pytest.raises(ConfigError, match=r"stuck_readings\.height_motion"):
        daemon_config_from_mapping({"stuck_readings": {"height_motion": 0.1}})


@pytest.mark.parametrize("channel", ["body_height_m", "wheel_height_m", "bellow_pressure_pa"])
def test_a_stuck_sensor_on_the_bench_is_safe_within_the_stuck_time_and_recovers(
        channel: str) -> None:
    """The paper plant, proposed_road, every reading judged after 50 ms, one stuck from 1.0
    to 1.6 s: SAFE (0 V) once it has kept its value 50 ms with its proof (the heights moved
    3 mm: the paper road's 1 Hz sine takes 50 to 140 ms; the valve held open), ACTIVE again
    after it moves."""
    scenario = dataclasses.replace(
        paper_scenario(), faults=(FaultSpec("stuck_sensor", 1.0, 1.6, channel),))
    settings = BenchSettings(core=CoreSettings(controller="proposed_road",
                                               stuck_readings=ON))
    run = run_back_to_back(scenario, settings, duration_s=2.5)
    time_s, states = run.series["time_s"], run.series["daemon_state"]
    safe = time_s[states == int(DaemonState.SAFE)]
    assert safe.size and 1.05 <= safe[0] <= 1.15 and safe[-1] < 1.65
    assert run.core.counters.safe_episodes == {STUCK_READING_CAUSE: 1}
    assert states[-1] == int(DaemonState.ACTIVE)
    in_safe = (time_s > safe[0]) & (time_s < 1.6)
    assert np.all(run.series["valve_voltage_v"][in_safe] == 0.0)


def test_the_defaults_judge_the_pressure_only() -> None:
    assert CoreSettings().stuck_readings.times_s == (0.0, 0.0, 0.05)


def test_a_stuck_reading_stays_stuck_until_it_moves_though_its_proof_is_gone() -> None:
    """The SAFE state closes the valve, which takes the pressure's proof away: the reading
    stays stuck (no re-engagement on it every 10 periods) until its value changes."""
    detector = StuckReadingDetector(ON, PERIOD_S)
    flags = [detector.update(0.001 * k, 0.0, 500.0, 3.0)[2] for k in range(30)]
    assert flags[-1]
    assert all(detector.update(0.001 * k, 0.0, 500.0, 0.0)[2] for k in range(100))
    assert not detector.update(0.0, 0.0, 510.0, 0.0)[2]


@pytest.mark.parametrize("controller", ["proposed_road", "lqr", "skyhook", "passive"])
def test_no_fault_free_road_of_a_corner_with_noisy_sensors_is_taken_for_a_stuck_one(
        controller: str) -> None:
    """Every reading judged after 50 ms on the physical corner, whose sensors carry noise
    (0.1 mm, 500 Pa): on the roads where the noise-free paper plant's readings kept still
    (class B at 10 m/s, a 5 cm x 2 m bump at 5 m/s, class C at 10 m/s), nothing is flagged."""
    from pneusus_hil.sim.scenario import with_plant_model
    from pneusus_hil.suite.definition import bump_case

    bump = bump_case(0.05, 2.0, 5.0).scenario()
    for scenario in (iso8608_scenario("B", 10.0, 1), bump, iso8608_scenario("C", 10.0, 1)):
        scenario = with_plant_model(scenario, "physical")
        core = corner_core_settings(scenario, controller, stuck_readings=ON)
        run = run_back_to_back(scenario, BenchSettings(core=core), duration_s=3.0)
        assert run.core.counters.stuck_reading_periods == 0, scenario.name


@pytest.mark.parametrize("controller", ["proposed_road", "lqr", "skyhook"])
def test_the_default_rules_take_no_fault_free_paper_road_for_a_stuck_sensor(
        controller: str) -> None:
    """The noise-free paper plant, where readings keep still most easily, with the body rule
    on too: the roads on which rules that were tried and left out flagged a reading (the
    5 cm x 2 m bump at 5 m/s for a wheel held by LQR and sky-hook, class B at 10 m/s for
    proposed_road's body at 0.05 s, class C at 10 m/s for a pressure beside a closed
    valve)."""
    from pneusus_hil.suite.definition import bump_case

    bump = bump_case(0.05, 2.0, 5.0).scenario()
    for scenario in (bump, iso8608_scenario("B", 10.0, 1), iso8608_scenario("C", 10.0, 1)):
        run = run_back_to_back(scenario, BenchSettings(core=CoreSettings(
            controller=controller, stuck_readings=BODY_AND_PRESSURE)), duration_s=3.0)
        assert run.core.counters.stuck_reading_periods == 0, scenario.name
