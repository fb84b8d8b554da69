"""Through the daemon: a bump beyond the widest funnel is no SAFE episode any more.

The physical corner's 12 cm x 3 m bump at 8 m/s (``scenarios/suite-robustness-physical.toml``)
lifts the body 10 cm above proposed_road's road-following reference. With ``beyond_widest =
"touch"`` (the behaviour before) the funnel supervision declared the intact controller's output
invalid twice (22 periods SAFE, then a second loss after the re-engagement restarted the
reference on the wheel in mid-bump); with the default ``move_reference`` the reference moves
and the daemon stays ACTIVE. And the other way round: a runaway (a stuck valve) still ends
in a funnel loss, because the reference moves for at most ``move_reference_limit_s``.
Simulated time (lock-step bench), 5 and 2 x 4 s of road.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from plant_emulator.faults import FaultSpec
from pneusus_hil.can.frames import DaemonState
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings, corner_core_settings
from pneusus_hil.suite.definition import load_suite

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "suite-robustness-physical.toml"

pytestmark = pytest.mark.slow


def _run(beyond_widest: str):
    case = next(c for c in load_suite(SUITE).cases if c.name == "bump-12cm-3m-8ms")
    scenario = case.scenario()
    parameters = ControllerParameters.from_table({"funnel": {"beyond_widest": beyond_widest}})
    core = corner_core_settings(scenario, "proposed_road", 500.0,
                                controller_parameters=parameters)
    return BackToBackBench(dataclasses.replace(scenario), BenchSettings(core=core)).run()


def test_the_daemon_stays_active_where_the_touching_funnel_went_safe() -> None:
    touching = _run("touch")
    assert touching.core.counters.funnel_losses >= 1
    moving = _run("move_reference")
    states = moving.series["daemon_state"]
    assert np.all(states == int(DaemonState.ACTIVE))
    assert moving.core.counters.funnel_losses == 0
    assert moving.emulator.divergence_time_s is None
    # Not bought with comfort: no worse than the run with the SAFE episodes.
    assert (moving.kpis["rms_acceleration_iso_wk_m_s2"]
            <= 1.01 * touching.kpis["rms_acceleration_iso_wk_m_s2"])


def test_a_runaway_still_ends_in_a_funnel_loss() -> None:
    """The paper plant with the valve stuck at +4 V from 1 s (class E at 10 m/s): the body
    runs away. The moving reference follows it for at most ``move_reference_limit_s``
    (0.5 s), so the funnel supervision still declares the output invalid; with a limit of
    60 s it never would (measured: 2 funnel losses against 0). At +10 V (the test before the
    heights' range made a saturated height SAFE) the body left the height sensors' range
    first, and the range sent the daemon SAFE before the funnel could (3 SAFE episodes with
    either limit)."""
    suite = SUITE.with_name("suite-robustness.toml")
    case = next(c for c in load_suite(suite).cases if c.name == "iso-E-10ms")
    stuck = FaultSpec("valve_stuck", 1.0, 4.0, parameters={"voltage_v": 4.0})
    scenario = dataclasses.replace(case.scenario(), faults=(stuck,), duration_s=4.0)
    losses = {}
    heights_saturated = []
    for limit_s in (0.5, 60.0):
        parameters = ControllerParameters.from_table(
            {"funnel": {"move_reference_limit_s": limit_s}})
        core = corner_core_settings(scenario, "proposed_road", 500.0,
                                    controller_parameters=parameters)
        run = BackToBackBench(scenario, BenchSettings(core=core)).run()
        losses[limit_s] = run.core.counters.funnel_losses
        heights_saturated.append(run.core.counters.height_range_periods)
    assert losses[0.5] >= 1
    assert losses[60.0] == 0
    assert heights_saturated == [0, 0]  # the funnel, not the heights' range, caught it
