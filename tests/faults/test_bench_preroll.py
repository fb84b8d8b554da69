"""The bench with and without its pre-roll (:class:`pneusus_hil.faults.bench.BenchSettings`
``preroll``): with it the plant waits at t = 0 until the daemon is ACTIVE; without it the plant
runs from the first frame at the daemon's 0 V until it engages, as on a car whose daemon
starts while it drives (``benchmarks/daemon_roads.py --no-preroll``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from pneusus_hil.can.frames import DaemonState
from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings
from pneusus_hil.sim.scenario import paper_scenario


def _moving_paper_start():
    """The paper scenario, starting 5 cm high and falling at 0.2 m/s, for 1 s."""
    scenario = paper_scenario()
    height_m, _, wheel_m, wheel_velocity_m_s, pressure_pa = scenario.initial_state
    state = (height_m, -0.2, wheel_m, wheel_velocity_m_s, pressure_pa)
    return dataclasses.replace(scenario, initial_state=state, duration_s=1.0)


def _run(preroll: bool):
    settings = BenchSettings(core=CoreSettings(controller="proposed_road", rate_hz=500.0),
                             preroll=preroll)
    return BackToBackBench(_moving_paper_start(), settings).run()


def test_with_the_preroll_the_plant_waits_for_the_engagement() -> None:
    run = _run(True)
    states = run.series["daemon_state"]
    assert run.preroll_s > 0.0
    assert np.all(states == int(DaemonState.ACTIVE))
    assert run.series["body_velocity_m_s"][0] == -0.2


def test_without_it_the_plant_runs_passive_until_the_daemon_engages() -> None:
    run = _run(False)
    states = run.series["daemon_state"]
    active = np.flatnonzero(states == int(DaemonState.ACTIVE))
    assert run.preroll_s == 0.0
    assert active.size and 10 <= active[0] < 200  # INIT, then STANDBY, then ACTIVE
    assert np.all(states[active[0]:] == int(DaemonState.ACTIVE))  # no SAFE after it
    assert np.all(run.series["valve_voltage_v"][:active[0]] == 0.0)
    body_m = run.series["body_height_m"]
    assert abs(body_m[active[0]] - body_m[0]) > 1e-3  # the corner moved meanwhile
    assert run.emulator.divergence_time_s is None
