"""A saturated pressure reading: the daemon does not drive it further (lock-step, sim time)."""

from __future__ import annotations

import numpy as np
import pytest

from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings
from pneusus_hil.suite.definition import iso8608_case


@pytest.mark.parametrize("controller", ["lqr", "skyhook"])
def test_the_paper_corner_does_not_collapse_when_its_pressure_reading_saturates(
    controller: str,
) -> None:
    """ISO 8608 class E at 10 m/s on the paper plant: the deviation model's pressure falls below
    the wire's -204 kPa within the first second and the reading saturates there. Without the
    core's range guard LQR went on venting (the controller's band at -350 kPa never saw the
    true value) and the corner collapsed at 1.34 s (sky-hook at about the same time)."""
    scenario = iso8608_case("E", 10.0, 7, duration_s=2.5).scenario()
    settings = BenchSettings(core=CoreSettings(controller=controller, rate_hz=500.0))
    run = BackToBackBench(scenario, settings).run()
    assert run.emulator.divergence_time_s is None
    assert run.core.counters.range_periods > 0  # the reading did saturate
    assert run.core.counters.range_guarded_periods > 0  # and the guard acted
    assert np.all(np.isfinite(run.series["valve_voltage_v"]))
