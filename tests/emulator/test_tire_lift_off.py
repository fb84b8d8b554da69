"""A lifted wheel falls back: the tire can only push (the departure from eq. 2 in model.py)."""

from __future__ import annotations

import numpy as np

from plant_emulator.model import QuarterCar
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import BumpRoad
from plant_emulator.scenario import PlantScenario
from plant_emulator.stepper import PlantStepper


def test_the_tire_force_never_exceeds_the_static_load() -> None:
    plant = QuarterCar(PlantParameters(), BumpRoad(0.08, 2.0, 20.0, 0.0), ConstantMass(550.0))
    static_load_n = (550.0 + 60.0) * PlantParameters().gravity_m_s2
    lifted = (0.0, 0.0, 0.05, 2.0, 0.0)  # wheel 5 cm above the road, moving up
    outputs = plant.outputs(0.5, lifted)
    assert outputs.wheel_lifted and outputs.tire_force_n == static_load_n
    assert outputs.relative_tire_force == 1.0


def test_a_wheel_thrown_off_a_bump_lands_and_the_car_settles() -> None:
    scenario = PlantScenario(name="jump", road=BumpRoad(0.08, 2.0, 20.0, 0.5),
                             mass=ConstantMass(550.0), initial_state=(0.0, 0.0, 0.0, 0.0, 0.0),
                             duration_s=5.0)
    stepper = PlantStepper(scenario, 1e-3)
    lifted_periods = 0
    while not stepper.finished and stepper.check():
        lifted_periods += stepper.plant.outputs(stepper.t_s, stepper.state).wheel_lifted
        stepper.advance(0.0)
    assert stepper.divergence_time_s is None
    assert lifted_periods > 10  # the wheel did leave the road
    series = stepper.series()
    tail = series["time_s"] > 4.0
    assert np.max(np.abs(series["body_height_m"][tail])) < 5e-3
    assert np.max(np.abs(series["wheel_height_m"][tail])) < 5e-3
