"""Violent but real wheel motion at 200 Hz does not lock the height validator out (lock-step,
simulated time)."""

from __future__ import annotations

import numpy as np
import pytest

from pneusus_hil.daemon.state_machine import DaemonState
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings, corner_core_settings
from pneusus_hil.suite.definition import bump_case


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["passive", "proposed_road"])
def test_a_sharp_bump_at_200_hz_keeps_the_daemon_active(controller: str) -> None:
    """A 12 cm x 1 m bump at 25 m/s on the physical corner, 200 Hz: on the crest the wheel
    turns faster than the validator's constant-acceleration prediction follows (a 2.1 cm miss
    against the 2 cm limit). Holding that prediction missed the next nine samples by up to
    38 cm and the daemon went SAFE for 150 ms ("sensor frames invalid"), whatever the
    controller; the next sample now confirms the motion and the axis re-acquires."""
    scenario = bump_case(0.12, 1.0, 25.0, plant="physical").scenario()
    core = corner_core_settings(scenario, controller, 200.0)
    run = BackToBackBench(scenario, BenchSettings(core=core)).run()
    assert run.core.counters.safe_episodes == {}
    assert np.all(run.series["daemon_state"] == int(DaemonState.ACTIVE))
    validator = run.core.estimator.kinematic
    assert validator.reacquisitions > 0 and validator.starts == 2  # no restart after a gap
