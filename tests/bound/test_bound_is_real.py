"""The bound is real and it bounds: the optimal command replayed open loop through the
emulator's plant gives the optimiser's Wk RMS, and no controller rides better than the bound
(on short roads at 200 Hz and on the quick suite)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plant_emulator.stepper import PlantStepper
from pneusus_hil.bound.run import COMFORT_KPI, compute_bound
from pneusus_hil.sim.comparison import plant_kpis
from pneusus_hil.suite.definition import bump_case, iso8608_case
from tests.cli.conftest import run_in_process

RATE_HZ = 200.0


@pytest.mark.slow
@pytest.mark.parametrize("case", [
    bump_case(0.05, 2.0, 10.0, start_time_s=0.5, duration_s=2.5),
    iso8608_case("B", 20.0, 1, duration_s=2.5),
], ids=lambda case: case.name)
def test_the_optimal_command_replayed_gives_the_optimisers_wk(case) -> None:
    scenario = case.scenario()
    result = compute_bound(scenario, RATE_HZ)
    assert result.improved, result.note
    # Replay independently: a fresh stepper fed the optimal command, held per period.
    voltage = result.series["valve_voltage_v"]
    stepper = PlantStepper(scenario, 1.0 / RATE_HZ)
    assert voltage.size == stepper.step_count
    while not stepper.finished and stepper.check():
        stepper.advance(float(voltage[stepper.index]))
    assert stepper.divergence_time_s is None
    assert np.max(np.abs(voltage)) <= scenario.controller.saturation_bound_v
    replayed = plant_kpis(stepper.series(), scenario)[COMFORT_KPI]
    assert replayed == pytest.approx(result.optimiser_wk_m_s2, rel=0.01)
    assert replayed == pytest.approx(result.wk_m_s2, rel=1e-9)
    controllers = [kpis[COMFORT_KPI] for name, kpis in result.controller_kpis.items()
                   if name not in result.diverged]
    assert result.wk_m_s2 < min(controllers)


@pytest.mark.slow
def test_no_controller_rides_better_than_the_bound_on_the_quick_suite(capsys, tmp_path) -> None:
    completed = run_in_process(capsys, "suite", "--quick", "--bound", "--rate-hz", "200",
                               "--out", str(tmp_path))
    assert completed.returncode == 0, completed.stderr
    rows = json.loads((tmp_path / "suite.json").read_text())["rows"]
    cases = {row["case"] for row in rows}
    assert len(cases) == 5
    for case in cases:
        bound = next(row for row in rows if row["case"] == case and row["controller"] == "bound")
        assert bound["bound_improved"] == 1.0, bound["bound_note"]  # the optimiser's own value
        bound_wk = bound[COMFORT_KPI]
        assert bound_wk is not None and math.isfinite(bound_wk)
        for row in rows:
            if row["case"] != case or row["controller"] == "bound" or row["diverged"]:
                continue  # a diverged run's Wk covers only the time before it diverged
            assert row[COMFORT_KPI] >= bound_wk, (case, row["controller"])
            assert row["share_of_achievable"] <= 1.0
    assert "Share of the achievable improvement" in (tmp_path / "summary.md").read_text()
