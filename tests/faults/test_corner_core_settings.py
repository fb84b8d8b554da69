"""The bench's daemon for a scenario's corner (:func:`pneusus_hil.faults.bench.
corner_core_settings`): what a daemon configured for that corner runs, where ``CoreSettings()``
alone is the paper corner's.

Found when a bench run on the physical corner used ``CoreSettings()``: its ``zero`` static
pressure took the corner's whole static pressure for an error, the controllers vented and the
corner sat 3-4.5 cm low while ACTIVE (README, Deployment).
"""

from __future__ import annotations

import numpy as np

from pneusus_hil.daemon.core import CoreSettings
from pneusus_hil.faults.bench import BenchSettings, corner_core_settings, run_back_to_back
from pneusus_hil.sim.scenario import (
    daemon_estimation_settings,
    daemon_static_pressure,
    paper_scenario,
    scenario_from_mapping,
)


def _flat_physical_corner(duration_s: float = 2.0):
    return scenario_from_mapping({
        "base": "iso8608-c", "duration_s": duration_s, "road": {"kind": "flat"},
        "mass": {"kind": "constant", "value_kg": 550.0}, "plant": {"model": "physical"},
    }, None, "flat physical corner")


def test_the_settings_are_the_corners_and_take_overrides() -> None:
    corner = _flat_physical_corner()
    settings = corner_core_settings(corner, "lqr", 200.0, bridge_limit_periods=6)
    estimator, validator = daemon_estimation_settings(corner)
    assert settings.static_pressure == daemon_static_pressure(corner)
    assert settings.static_pressure.mode == "estimated"
    assert (settings.estimator, settings.validator) == (estimator, validator)
    assert settings.controller_parameters == corner.controller
    assert (settings.controller, settings.rate_hz, settings.bridge_limit_periods) == (
        "lqr", 200.0, 6)
    paper = corner_core_settings(paper_scenario(), "proposed")
    assert paper.static_pressure == CoreSettings().static_pressure  # "zero": the paper corner


def test_on_the_physical_corner_the_daemon_holds_ride_height_only_with_them() -> None:
    corner = _flat_physical_corner()
    deflection_mm = {}
    for name, core in (("corner", corner_core_settings(corner, "proposed_road")),
                       ("default", CoreSettings(controller="proposed_road"))):
        run = run_back_to_back(corner, BenchSettings(core=core))
        series = run.series
        warned = bool(run.core.static_pressure.zero_mode_warning)
        assert warned == (name == "default"), name  # the paper corner's daemon says so
        late = series["time_s"] >= 1.5
        deflection = series["body_height_m"][late] - series["wheel_height_m"][late]
        deflection_mm[name] = 1e3 * float(np.max(np.abs(deflection)))
    assert deflection_mm["corner"] < 5.0, deflection_mm
    assert deflection_mm["default"] > 20.0, deflection_mm  # the paper corner's daemon vents it
