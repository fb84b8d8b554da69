"""The bound's warm start and replay on the physical corner: its seven states are recorded
columns, and a replay of a run's commands through the stepper is that run (no solve here:
IPOPT does not converge on this plant yet, see the README)."""

from __future__ import annotations

import numpy as np

from plant_emulator.stepper import PlantStepper
from pneusus_hil.bound.plant import PhysicalPlantModel, optimisable_plant
from pneusus_hil.bound.run import replay
from pneusus_hil.sim.comparison import run_comparison
from pneusus_hil.sim.scenario import scenario_from_mapping

RATE_HZ = 200.0


def test_a_physical_run_replays_and_holds_the_whole_state() -> None:
    scenario = scenario_from_mapping(
        {"base": "bump", "duration_s": 1.0, "plant": {"model": "physical"},
         "road": {"kind": "bump", "amplitude_m": 0.03, "length_m": 2.0, "speed_m_s": 10.0,
                  "start_time_s": 0.2}, "initial_state": {"bellow_pressure_pa": 0.0}},
        None, "physical-bump")
    run = run_comparison(scenario, ["lqr"], RATE_HZ).runs["lqr"]
    stepper = PlantStepper(scenario, 1.0 / RATE_HZ)
    plant = optimisable_plant(stepper.plant)
    assert isinstance(plant, PhysicalPlantModel) and len(plant.state_names) == 7
    states = np.array([run.series[name] for name in stepper.plant.state_names])
    np.testing.assert_array_equal(states[:, 0], np.array(stepper.state))
    series, divergence_time_s = replay(scenario, 1.0 / RATE_HZ, run.series["valve_voltage_v"])
    assert divergence_time_s is None
    for name in stepper.columns:
        np.testing.assert_array_equal(series[name], run.series[name], err_msg=name)
    limits = plant.physical_limits()
    from plant_emulator.ops import SCALAR_OPS

    for k in range(1, states.shape[1]):
        values = plant.path_values(SCALAR_OPS, states[:, k])
        assert all(limit.lower <= value <= limit.upper
                   for limit, value in zip(limits, values, strict=True))
