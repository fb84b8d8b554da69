"""``[plant] model``: the scenario picks the plant; the stepper, the recorded rows, the full-state
measurement and the emulator core work with either (simulated time)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.model import QuarterCar
from plant_emulator.physical_corner import PHYSICAL_EXTRA_COLUMNS, PhysicalCorner
from plant_emulator.physical_parameters import PhysicalParameters, SensorParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import FlatRoad
from plant_emulator.stepper import PLANT_COLUMNS, PlantStepper
from pneusus_hil.control.base import Measurement
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import FullStateMeasurement
from pneusus_hil.sim.scenario import scenario_from_mapping

PERIOD_S = 0.002


def physical(spec: dict | None = None, **plant: object) -> object:
    values = {"base": "bump", "duration_s": 1.0, **(spec or {})}
    values["plant"] = {"model": "physical", **plant}
    return scenario_from_mapping(values, "test.toml", "physical-test")


def test_the_model_field_chooses_the_plant_and_its_parameters() -> None:
    paper = scenario_from_mapping({"base": "bump"}, None, "paper-test")
    assert paper.plant_model == "paper" and paper.sensors is None
    assert isinstance(PlantStepper(paper, PERIOD_S).plant, QuarterCar)
    corner = physical(supply_pressure_pa=9e5, sensors={"pressure_noise_std_pa": 100.0})
    assert corner.plant_model == "physical"
    assert corner.plant == PhysicalParameters(supply_pressure_pa=9e5)
    assert corner.sensors == SensorParameters(pressure_noise_std_pa=100.0)
    stepper = PlantStepper(corner, PERIOD_S)
    assert isinstance(stepper.plant, PhysicalCorner) and stepper.plant.model == "physical"
    assert len(stepper.state) == 7
    # Without a [plant.sensors] table the corner keeps its sensor model's defaults.
    assert physical().sensors == SensorParameters()
    explicit_paper = scenario_from_mapping(
        {"plant": {"model": "paper", "valve_flow_gain_kg_s_v": 0.002}}, None, "p")
    assert explicit_paper.plant.valve_flow_gain_kg_s_v == 0.002


@pytest.mark.parametrize(("spec", "field", "allowed"), [
    ({"plant": {"model": "electric"}}, "plant.model", "allowed: paper, physical"),
    ({"plant": {"sensors": {"seed": 2}}}, "plant.sensors", 'only with plant.model = "physical"'),
    ({"plant": {"model": "physical", "valve_flow_gain_kg_s_v": 0.002}},
     "plant.valve_flow_gain_kg_s_v", "unknown"),
    ({"plant": {"model": "physical", "sensors": {"bandwidth": 1.0}}}, "plant.sensors.bandwidth",
     "unknown"),
    ({"plant": {"model": "physical"}, "mass": {"kind": "constant", "value_kg": 300.0}}, "mass",
     "between 0 and the supply"),
    ({"plant": {"model": "physical"}, "mass": {"kind": "constant", "value_kg": 800.0}}, "mass",
     "between 0 and the supply"),
    ({"plant": {"model": "physical"}, "initial_state": {"bellow_pressure_pa": -4e5}},
     "initial_state.bellow_pressure_pa", "above vacuum"),
])
def test_a_bad_plant_choice_names_the_field(spec: dict, field: str, allowed: str) -> None:
    with pytest.raises(ConfigError) as error:
        scenario_from_mapping({"base": "bump", **spec}, "test.toml", "bad")
    assert error.value.field == field, str(error.value)
    assert allowed in str(error.value) and "test.toml" in str(error.value)


def test_the_design_coordinates_of_the_start_round_trip() -> None:
    car = PhysicalCorner(PhysicalParameters(), FlatRoad(), ConstantMass(620.0))
    assert car.initial_state((0.0,) * 5) == pytest.approx(car.static_state(620.0), rel=1e-15)
    generator = random.Random(7)
    for _ in range(200):
        design = (generator.uniform(-0.05, 0.05), generator.uniform(-1, 1),
                  generator.uniform(-0.03, 0.03), generator.uniform(-1, 1),
                  generator.uniform(-2e5, 4e5))
        state = car.initial_state(design)
        assert state[5] == 0.0 and car.air_temperature_k(state) == pytest.approx(293.15)
        assert car.design_state(0.0, state) == pytest.approx(design, rel=1e-9, abs=1e-6)


def test_the_physical_row_holds_the_design_state_and_the_whole_state() -> None:
    scenario = physical({"initial_state": {"body_height_m": 0.01, "bellow_pressure_pa": 2e4}})
    stepper = PlantStepper(scenario, PERIOD_S)
    plant = stepper.plant
    assert stepper.columns == (*PLANT_COLUMNS, *PHYSICAL_EXTRA_COLUMNS)
    states = []
    while not stepper.finished and stepper.check():
        states.append(stepper.state)
        stepper.advance(3.0 * math.sin(8.0 * stepper.t_s))
    series = stepper.series()
    assert tuple(series) == stepper.columns and stepper.divergence_time_s is None
    assert series["bellow_pressure_pa"][0] == pytest.approx(2e4, rel=1e-9)
    whole = np.array([series[name] for name in plant.state_names]).T
    np.testing.assert_array_equal(whole, np.array(states))
    for k in (0, 100, len(states) - 1):
        t_s = k * PERIOD_S
        design = plant.design_state(t_s, states[k])
        assert series["bellow_pressure_pa"][k] == design[4]
        assert series["bellow_gauge_pressure_pa"][k] == pytest.approx(
            plant.sensor_values(t_s, states[k])[2], rel=1e-15)
        # The deviation is the gauge pressure above the true load's static gauge pressure.
        static_gauge_pa = plant.static_pressure_pa(550.0) - plant.parameters.atmospheric_pressure_pa
        assert design[4] == pytest.approx(series["bellow_gauge_pressure_pa"][k] - static_gauge_pa,
                                          abs=1e-6)
    measurement = FullStateMeasurement().measure(0.5, states[250], plant)
    assert measurement == Measurement(*plant.design_state(0.5, states[250]), sprung_mass_kg=550.0)


def test_the_paper_plant_row_is_its_state() -> None:
    scenario = scenario_from_mapping({"base": "paper", "duration_s": 0.2}, None, "paper")
    stepper = PlantStepper(scenario, PERIOD_S)
    assert stepper.columns == PLANT_COLUMNS and stepper.state == scenario.initial_state
    states = []
    while not stepper.finished and stepper.check():
        states.append(stepper.state)
        stepper.advance(1.0)
    series = stepper.series()
    names = ("body_height_m", "body_velocity_m_s", "wheel_height_m", "wheel_velocity_m_s",
             "bellow_pressure_pa")
    np.testing.assert_array_equal(np.array([series[n] for n in names]).T, np.array(states))
    assert stepper.plant.sensor_reading(0.0, states[0]) == (0.05, 0.0, 0.5e5)


def test_runaway_limits_are_the_plants_own() -> None:
    stepper = PlantStepper(physical(), PERIOD_S)
    assert stepper.check()
    state = list(stepper.state)
    state[4] = math.nan  # the air mass
    stepper.state = tuple(state)
    assert not stepper.check() and stepper.divergence_time_s == 0.0
    assert "runaway" in stepper.divergence_reason
    stepper = PlantStepper(physical(), PERIOD_S)
    state = list(stepper.state)
    state[5] = 11.0  # a spool far beyond its travel
    stepper.state = tuple(state)
    assert not stepper.check()


def test_sensor_readings_are_one_sample_per_time_and_feed_the_emulator(codec) -> None:
    scenario = physical(sensors={"pressure_noise_std_pa": 800.0, "height_noise_std_m": 2e-4})
    core = EmulatorCore(scenario, PERIOD_S, codec)
    frames = [core.sensor_frame() for _ in range(5)]  # the pre-roll repeats the t = 0 frame
    assert all(frame == frames[0] for frame in frames)
    reading = core.stepper.sensor_reading()
    assert frames[0].body_height_m == reading[0] and frames[0].bellow_pressure_pa == reading[2]
    true_gauge_pa = core.plant.sensor_values(0.0, core.state)[2]
    assert reading[2] != true_gauge_pa and abs(reading[2] - true_gauge_pa) < 5 * 800.0
    gauges = []
    for _ in range(400):
        core.advance()
        gauges.append(core.sensor_frame().bellow_pressure_pa - core.series()[
            "bellow_gauge_pressure_pa"][-1])
    # At rest the readings scatter around the truth with the configured noise.
    assert np.std(gauges) == pytest.approx(800.0, rel=0.15)
    # Equal seeds, equal readings: a second corner reads the same numbers.
    again = EmulatorCore(scenario, PERIOD_S, codec)
    assert again.sensor_frame() == frames[0]


def test_a_valve_stuck_at_minus_ten_volts_rests_on_the_stop_and_stays_finite() -> None:
    stepper = PlantStepper(physical({"duration_s": 2.0}), PERIOD_S)
    while not stepper.finished and stepper.check():
        stepper.advance(-10.0)
    series = stepper.series()
    assert stepper.divergence_time_s is None and stepper.index == stepper.step_count
    deflection = series["body_height_m"] - series["wheel_height_m"]
    gap_m = PhysicalParameters().compression_stop_gap_m
    assert deflection.min() < -gap_m and deflection[-1] > -gap_m - 0.03
    assert series["bellow_gauge_pressure_pa"][-1] < 5e3
    assert np.all(np.isfinite(np.array([series[name] for name in stepper.columns])))


def test_with_plant_model_moves_a_scenario_to_the_other_plant() -> None:
    from pneusus_hil.sim.scenario import paper_scenario, with_plant_model

    paper = paper_scenario()
    assert with_plant_model(paper, "paper") is paper
    corner = with_plant_model(paper, "physical")
    assert corner.plant == PhysicalParameters() and corner.sensors == SensorParameters()
    for field in ("road", "mass", "initial_state", "duration_s", "controller", "name"):
        assert getattr(corner, field) == getattr(paper, field)
    back = with_plant_model(corner, "paper")
    assert back == paper
    heavy = scenario_from_mapping({"mass": {"kind": "constant", "value_kg": 900.0}}, None, "h")
    with pytest.raises(ConfigError, match="between 0 and the supply"):
        with_plant_model(heavy, "physical", "--plant")
    with pytest.raises(ConfigError, match="--plant = 'x'"):
        with_plant_model(paper, "x", "--plant")
