"""Daemon reactions to each fault class on the back-to-back bench, in simulated time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant_emulator.faults import FaultSpec
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.funnel import FunnelSettings
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from pneusus_hil.faults.bench import BenchRun, BenchSettings, run_back_to_back
from pneusus_hil.faults.reactions import (
    FaultCase,
    FaultReaction,
    default_cases,
    measure_reaction,
    reaction_of,
    reaction_table,
)
from pneusus_hil.sim.hil_reference import run_hil_reference
from pneusus_hil.sim.scenario import paper_scenario

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

DURATION_S = 2.5
START_S, END_S = 1.5, 1.7
CASES = {case.name: case for case in default_cases(START_S, END_S)}


@pytest.fixture(scope="module")
def reference() -> BenchRun:
    return run_back_to_back(paper_scenario(), duration_s=DURATION_S)


@pytest.fixture(scope="module")
def campaign(reference: BenchRun) -> dict[str, tuple[FaultReaction, BenchRun]]:
    """Every default case once: its reaction and its run."""
    result = {}
    for name, case in CASES.items():
        scenario = dataclasses.replace(paper_scenario(), faults=(case.spec,))
        run = run_back_to_back(scenario, duration_s=DURATION_S)
        result[name] = (reaction_of(case, run, reference), run)
    return result


@pytest.fixture
def react(campaign: dict[str, tuple[FaultReaction, BenchRun]]):
    return lambda _reference, name: campaign[name][0]


def test_the_fault_free_bench_is_the_offline_hil_reference_exactly() -> None:
    scenario = paper_scenario()
    bench = run_back_to_back(scenario, duration_s=1.0)
    offline = run_hil_reference(scenario, "proposed", 500.0, Codec.from_dbc(), duration_s=1.0)
    for column in ("body_height_m", "bellow_pressure_pa", "valve_voltage_v"):
        np.testing.assert_array_equal(bench.series[column], offline.series[column])
    assert bench.funnel_held and set(bench.series["daemon_state"]) == {2.0}


@pytest.mark.parametrize(("name", "counted", "latest_s"), [
    ("sensor outage (drop 100 %)", "timeout", 0.004),
    ("wrong length (7 bytes)", "length", 0.004),
    ("wrong Data ID (ValveCommand's)", "crc", 0.004),
    ("counter frozen", "repeated", 0.016),
    ("counter skips 1 per frame", "lost", 0.010),
    ("babbling on the sensor id 2 kHz", "length", 0.004),
])
def test_lost_or_invalid_sensor_frames_go_safe_within_a_few_periods_and_recover(
    reference: BenchRun, react, name: str, counted: str, latest_s: float
) -> None:
    reaction = react(reference, name)
    assert reaction.left_active_after_s is not None
    assert reaction.left_active_after_s <= latest_s + 1e-9
    assert reaction.states == "AFSA"  # SAFE, STANDBY after 10 good periods, ACTIVE again
    assert reaction.counts[counted] > 0
    assert reaction.recovery_s is not None and reaction.recovery_s < 0.5


def test_every_bad_frame_of_the_window_is_counted(reference: BenchRun, react) -> None:
    frames_in_window = round((END_S - START_S) * 500)
    assert react(reference, "wrong length (7 bytes)").counts["length"] == frames_in_window
    assert react(reference, "wrong Data ID (ValveCommand's)").counts["crc"] == frames_in_window


@pytest.mark.parametrize("name", [
    "drop 10 % (single frames)",
    "delay 1 ms + jitter 0..2 ms",
    "CRC corrupted (p 0.2)",
    "babbling node 2 kHz, random ids",
    "valve flow 50 %",
    "body height gain 1.2",
])
def test_tolerated_faults_keep_the_daemon_active_and_e1_in_the_funnel(
    reference: BenchRun, react, name: str
) -> None:
    reaction = react(reference, name)
    assert reaction.states == "A" and reaction.safe_entries == 0
    assert reaction.funnel_held and reaction.recovery_s == 0.0


def test_bridged_frames_are_counted(reference: BenchRun, react) -> None:
    drops = react(reference, "drop 10 % (single frames)")
    assert drops.counts["held"] > 0 and drops.counts["lost"] > 0
    babble = react(reference, "babbling node 2 kHz, random ids")
    assert babble.counts["unknown id"] > 0 and babble.counts["held"] == 0


def test_commands_stay_finite_and_in_range_under_every_fault(campaign) -> None:
    for name, (_, run) in campaign.items():
        voltage = run.series["valve_voltage_v"]
        assert np.all(np.isfinite(voltage)) and np.all(np.abs(voltage) <= 10.0), name
        assert run.emulator.divergence_time_s is None, name


def test_every_re_engagement_continues_the_command_within_the_rate_limit(campaign) -> None:
    """Issue 12: around every re-engagement of every fault row, no applied step (the one from
    the last SAFE period included) and no first command exceeds the gate's 10 V per period
    (plus the wire's 1 mV resolution, in which the applied voltages are measured)."""
    limit_v = 5000.0 / 500.0 + 0.001
    found = 0
    for name, (reaction, _) in campaign.items():
        for item in reaction.takeovers:
            found += 1
            assert item.max_step_v <= limit_v and item.first_step_v <= limit_v, name
    assert found >= 8  # the outage, corruption and drop rows re-engage


def test_measure_reaction_runs_one_case(reference: BenchRun, campaign) -> None:
    again = measure_reaction(CASES["valve flow 50 %"], reference, duration_s=DURATION_S)
    assert again == campaign["valve flow 50 %"][0]


def test_the_table_has_one_row_per_case(reference: BenchRun, react) -> None:
    reactions = [react(reference, name) for name in ("valve flow 50 %", "sensor outage "
                                                     "(drop 100 %)")]
    table = reaction_table(reactions).splitlines()
    assert len(table) == 4 and table[2].startswith("| valve flow 50 % | A |")
    assert "not noticed" in table[2] and "timeout 1" in table[3]


@pytest.mark.slow
def test_funnel_supervision_turns_a_runaway_after_a_stuck_sensor_into_a_restart() -> None:
    """Without it the proposed controller drives the plant away once the sensor unsticks.

    With the paper's funnel, which breaks; the default re-planning funnel recovers without the
    supervision (0.70 s after the fault, measured), so it is pinned here. The stuck-reading
    check, which would take the daemon SAFE 50 ms into the fault, is off: this is the net
    under it, for a sensor that sticks where the corner does not visibly move."""
    scenario = paper_scenario()
    case = FaultCase("stuck body height", FaultSpec("stuck_sensor", 3.0, 3.5, "body_height_m"))
    paper_funnel = ControllerParameters(funnel=FunnelSettings(mode="paper"))
    results = {}
    for periods in (0, 5):
        settings = BenchSettings(core=CoreSettings(
            funnel_loss_periods=periods, controller_parameters=paper_funnel,
            stuck_readings=StuckReadingSettings(body_height_time_s=0.0)))
        reference = run_back_to_back(scenario, settings, duration_s=6.0)
        run = run_back_to_back(dataclasses.replace(scenario, faults=(case.spec,)), settings,
                               duration_s=6.0)
        results[periods] = reaction_of(case, run, reference)
    assert results[0].recovery_s is None and results[0].min_margin_m < -0.1
    assert results[5].recovery_s is not None and results[5].recovery_s < 1.0
    assert results[5].counts["funnel lost"] >= 1 and results[5].states.endswith("A")


@pytest.mark.slow
@pytest.mark.parametrize(("probability", "holds"), [(0.1, True), (0.3, False)])
def test_random_drops_on_the_paper_scenario(probability: float, holds: bool) -> None:
    """The bisection of benchmarks/fault_table.py: the funnel holds up to 0.121 (10 seeds)."""
    spec = FaultSpec("drop", 0.0, parameters={"probability": probability}, seed=1)
    run = run_back_to_back(dataclasses.replace(paper_scenario(), faults=(spec,)))
    assert run.funnel_held is holds
