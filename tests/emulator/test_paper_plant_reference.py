"""The paper plant's offline results equal values stored before its right-hand side was
rewritten against ``ops`` (plant_emulator.model): KPIs and final states to 1e-12 relative.

The stored values (``data/paper_plant_reference.json``) were recorded with the previous
``QuarterCar.derivative`` (commit "Record paper-plant reference runs"), except
``bump-lqr-500hz``, recorded again for a deliberate change of the controller (the collapse floor
and recovery of the pressure guard, :class:`~pneusus_hil.control.base.PressureGuard`; the other
four runs unchanged), and ``iso8608-c-skyhook-500hz``, recorded again for the ride-height
balance (:mod:`pneusus_hil.control.balance`; Wk 0.5038036020 -> 0.5038034760 m/s^2, the other
four runs unchanged). Record again only for a deliberate change of the plant, every case or
the cases named::

    .venv/bin/python -m tests.emulator.test_paper_plant_reference --record [NAME ...]
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import bump_scenario, iso8608_scenario, paper_scenario

REFERENCE_PATH = Path(__file__).parent / "data" / "paper_plant_reference.json"
RELATIVE_TOLERANCE = 1e-12
STATE_COLUMNS = ("body_height_m", "body_velocity_m_s", "wheel_height_m", "wheel_velocity_m_s",
                 "bellow_pressure_pa")

#: (case name, scenario factory, controller, rate Hz, duration s); the first one is fast.
CASES = (
    ("paper-passive-200hz", paper_scenario, "passive", 200.0, 10.0),
    ("paper-cfc-1000hz", paper_scenario, "cfc", 1000.0, 10.0),
    ("paper-proposed-1000hz", paper_scenario, "proposed", 1000.0, 10.0),
    ("iso8608-c-skyhook-500hz", iso8608_scenario, "skyhook", 500.0, 10.0),
    ("bump-lqr-500hz", bump_scenario, "lqr", 500.0, 5.0),
)


def run_case(factory, controller: str, rate_hz: float, duration_s: float) -> dict:
    """KPIs (finite ones) and the final state of one offline run."""
    scenario = factory()
    result = run_closed_loop(scenario, make_controller(controller, scenario.controller, rate_hz),
                             rate_hz, duration_s=duration_s)
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    return {
        "kpis": {key: value for key, value in kpis.items() if math.isfinite(value)},
        "final_state": [float(result.series[name][-1]) for name in STATE_COLUMNS],
    }


def _close(actual: float, expected: float) -> bool:
    return abs(actual - expected) <= RELATIVE_TOLERANCE * max(abs(expected), 1e-300)


def _check(name: str) -> None:
    reference = json.loads(REFERENCE_PATH.read_text())[name]
    _, factory, controller, rate_hz, duration_s = next(c for c in CASES if c[0] == name)
    actual = run_case(factory, controller, rate_hz, duration_s)
    assert set(reference["kpis"]) <= set(actual["kpis"])  # KPIs added since keep the others
    for key, expected in reference["kpis"].items():
        assert _close(actual["kpis"][key], expected), (key, actual["kpis"][key], expected)
    for column, value, expected in zip(STATE_COLUMNS, actual["final_state"],
                                       reference["final_state"], strict=True):
        assert _close(value, expected), (column, value, expected)


def test_paper_scenario_passive_equals_the_stored_run() -> None:
    _check("paper-passive-200hz")


@pytest.mark.slow
@pytest.mark.parametrize("name", [case[0] for case in CASES[1:]])
def test_closed_loops_equal_the_stored_runs(name: str) -> None:
    _check(name)


if __name__ == "__main__" and "--record" in sys.argv:
    named = [argument for argument in sys.argv[1:] if argument != "--record"]
    unknown = sorted(set(named) - {case[0] for case in CASES})
    if unknown:
        sys.exit(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(c[0] for c in CASES)}")
    stored = json.loads(REFERENCE_PATH.read_text()) if named else {}
    for name, *rest in CASES:
        if not named or name in named:
            stored[name] = run_case(*rest)
    REFERENCE_PATH.write_text(json.dumps(stored, indent=1) + "\n")
    print(f"wrote {REFERENCE_PATH}")
