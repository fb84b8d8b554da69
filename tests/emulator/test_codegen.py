"""The compiled plant periods (paper plant, physical corner) equal the traced code bit for bit
(one model, two speeds)."""

from __future__ import annotations

import dataclasses
import math
import random
import re
from collections.abc import Callable

import numpy as np
import pytest

from plant_emulator import compiled_periods
from plant_emulator.codegen import TRACING_OPS, Tracer, compile_period
from plant_emulator.compiled_periods import (
    GENERATED_SUBSTEPS,
    compiled_period,
    structural_period,
)
from plant_emulator.integrator import rk4_hold
from plant_emulator.model import QuarterCar
from plant_emulator.plants import make_plant
from plant_emulator.profiles import StepMass
from plant_emulator.stepper import PlantStepper
from pneusus_hil import native
from pneusus_hil.sim.scenario import (
    bump_scenario,
    iso8608_scenario,
    paper_scenario,
    scenario_from_mapping,
)

SCENARIOS = {
    "paper": paper_scenario(),
    "iso8608-c": iso8608_scenario(),
    "bump": bump_scenario(),
}


@pytest.mark.parametrize("substeps", [1, 2, 5])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_compiled_period_is_rk4_hold_and_outputs_exactly(name: str, substeps: int) -> None:
    scenario = SCENARIOS[name]
    mass = StepMass(550.0, 650.0, 0.5) if name == "bump" else scenario.mass
    car = QuarterCar(scenario.plant, scenario.road, mass)
    period_s = 1e-3 * substeps
    period = car.period_function(period_s, substeps)
    rng = random.Random(substeps)
    for _ in range(300):
        t_s = rng.uniform(0.0, 10.0)
        # Include states where the tire lifts off and the bellow height floor acts.
        state = (rng.gauss(0, 0.05), rng.gauss(0, 0.5), rng.gauss(0, 0.05), rng.gauss(0, 1.0),
                 rng.gauss(0, 2e5))
        voltage = rng.uniform(-10.0, 10.0)
        expected_state = rk4_hold(car.derivative, t_s, state, voltage, period_s, substeps)
        outputs = car.outputs(t_s, state)
        expected = (*expected_state, *state, outputs.road_height_m, outputs.sprung_mass_kg,
                    outputs.body_acceleration_m_s2, outputs.relative_suspension_deflection,
                    outputs.relative_tire_force)
        assert period(t_s, *state, voltage) == expected


PHYSICAL_ROADS = {
    "iso8608-c": {"kind": "iso8608", "road_class": "C", "speed_m_s": 20.0, "seed": 1},
    "bump": {"kind": "bump", "amplitude_m": 0.08, "length_m": 2.0, "speed_m_s": 10.0,
             "start_time_s": 1.0},
}


@pytest.mark.parametrize("substeps", [1, 2, 5])
@pytest.mark.parametrize("road", sorted(PHYSICAL_ROADS))
def test_the_physical_corners_compiled_period_is_its_generic_period_exactly(
    road: str, substeps: int
) -> None:
    scenario = scenario_from_mapping({
        "plant": {"model": "physical"}, "road": PHYSICAL_ROADS[road],
        "mass": {"kind": "step", "initial_kg": 550.0, "final_kg": 650.0, "step_time_s": 0.5},
    }, None, "test")
    corner = make_plant(scenario)
    period_s = 1e-3 * substeps
    period = corner.period_function(period_s, substeps)
    rest = corner.initial_state((0.0, 0.0, 0.0, 0.0, 0.0))
    rng = random.Random(substeps)
    for _ in range(300):
        t_s = rng.uniform(0.0, 5.0)
        # Heights into both bump stops and tire lift-off, the spool beyond its travel, air from
        # 0.3 to 1.7 times the rest mass, heated and cooled.
        state = (rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.5), rng.gauss(0.0, 0.05),
                 rng.gauss(0.0, 1.0), rest[4] * rng.uniform(0.3, 1.7), rng.uniform(-1.2, 1.2),
                 rest[6] * rng.uniform(0.9, 1.1))
        voltage = rng.uniform(-12.0, 12.0)
        expected_state = rk4_hold(corner.derivative, t_s, state, voltage, period_s, substeps)
        outputs = corner.outputs(t_s, state)
        expected = (*expected_state, *corner.design_state(t_s, state), outputs.road_height_m,
                    outputs.sprung_mass_kg, outputs.body_acceleration_m_s2,
                    outputs.relative_suspension_deflection, outputs.relative_tire_force,
                    *corner.extra_values(t_s, state))
        assert period(t_s, *state, voltage) == expected


def test_a_physical_run_through_the_compiled_period_is_the_generic_run_float_for_float(
) -> None:
    scenario = scenario_from_mapping({
        "plant": {"model": "physical"}, "duration_s": 1.5, "road": PHYSICAL_ROADS["bump"],
    }, None, "test")
    runs = []
    for compiled in (True, False):
        stepper = PlantStepper(scenario, 2e-3)
        assert stepper._period is not None  # the corner has a compiled period
        if not compiled:
            stepper._period = None
        rng = random.Random(7)
        while not stepper.finished and stepper.check():
            stepper.advance(rng.uniform(-10.0, 10.0))
        runs.append(stepper.series())
    assert runs[0].keys() == runs[1].keys()
    for name in runs[0]:
        assert np.array_equal(runs[0][name], runs[1][name], equal_nan=True), name


def test_the_road_and_load_are_evaluated_once_per_distinct_time() -> None:
    scenario = SCENARIOS["paper"]
    car = QuarterCar(scenario.plant, scenario.road, scenario.mass)
    folded = compile_period(car, "paper_period", 1e-3, 1, *car.period_equations()).source
    for source in (folded, structural_period(car, 1).source):
        # Three times (t, t + h/2, t + h), three functions of time each (road, rate, load).
        assert len(re.findall(r"_c\d+\(", source)) == 9
        assert len(re.findall(r"_c\d+\(t_s\)", source)) == 3


def _symbolic_period(car: QuarterCar, period_s: float, substeps: int) -> Callable[..., tuple]:
    """The structural (symbolic-parameter) source of ``car``'s period, compiled by Python and
    bound to its numbers as :func:`compiled_period` binds the C build."""
    structure = structural_period(car, substeps)
    namespace: dict[str, object] = {"_math": math, "Callable": Callable}
    exec(compile(structure.source, "<structural>", "exec"), namespace)
    functions = (car.road.height_m, car.road.velocity_m_s, car.mass.mass_kg)
    make = namespace[f"make_{structure.name}"]
    return make(period_s, *(getattr(car.parameters, name) for name in structure.parameters),
                *(functions[role] for role in structure.roles))


@pytest.mark.parametrize("substeps", GENERATED_SUBSTEPS)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_the_symbolic_parameter_source_is_the_folded_source_exactly(
        name: str, substeps: int) -> None:
    """What the build compiles to C computes the same floats as the folded source, for other
    parameters than the ones traced (the structure is the model's, not a plant's)."""
    scenario = SCENARIOS[name]
    rng = random.Random(substeps)
    plant = dataclasses.replace(scenario.plant, valve_flow_gain_kg_s_v=rng.uniform(5e-4, 3e-3),
                                suspension_stiffness_n_m=rng.uniform(1e4, 2e4),
                                modelling_error_amplitude_m_s3=rng.uniform(0.0, 0.5))
    car = QuarterCar(plant, scenario.road, StepMass(550.0, 650.0, 0.5))
    period_s = 1e-3 * substeps
    folded = compile_period(car, "paper_period", period_s, substeps, *car.period_equations())
    symbolic = _symbolic_period(car, period_s, substeps)
    for _ in range(200):
        t_s = rng.uniform(0.0, 10.0)
        state = (rng.gauss(0, 0.05), rng.gauss(0, 0.5), rng.gauss(0, 0.05), rng.gauss(0, 1.0),
                 rng.gauss(0, 2e5))
        voltage = rng.uniform(-10.0, 10.0)
        assert symbolic(t_s, *state, voltage) == folded(t_s, *state, voltage)


def test_the_c_period_is_used_where_it_is_built() -> None:
    scenario = SCENARIOS["paper"]
    car = QuarterCar(scenario.plant, scenario.road, scenario.mass)
    if native.status() != "compiled":
        assert compiled_period(car, 1e-3, 1) is None
        pytest.skip(f"the modules run from source here ({native.status()})")
    assert compiled_period(car, 1e-3, 1) is not None
    assert not hasattr(car.period_function(1e-3, 1), "source")  # the C build's
    assert hasattr(car.period_function(7e-3, 7), "source")  # 7 substeps: not built, folded


def test_traced_values_have_no_truth_value() -> None:
    tracer = Tracer()
    x = tracer.argument("x")
    with pytest.raises(TypeError):
        bool(x < 1.0)
    f = tracer.compile("f", (TRACING_OPS.fmax(x, 0.5) * 2.0, TRACING_OPS.sqrt(x), -x))
    assert f(4.0) == (8.0, 2.0, -4.0)
    assert f(0.25) == (1.0, 0.5, -0.25)
    assert math.isnan(f(math.nan)[0]) is False  # fmax(nan, 0.5) is 0.5, as SCALAR_OPS' fmax


def test_a_model_changed_since_the_build_falls_back_to_the_folded_source(
        monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = SCENARIOS["paper"]
    car = QuarterCar(scenario.plant, scenario.road, scenario.mass)
    if native.status() != "compiled":
        pytest.skip(f"the modules run from source here ({native.status()})")
    structure = structural_period(car, 1)
    changed = structure._replace(digest="0" * 64)  # what another model's trace would record
    monkeypatch.setitem(compiled_periods._structures, (QuarterCar, 1), changed)
    assert compiled_period(car, 1e-3, 1) is None
    assert hasattr(car.period_function(1e-3, 1), "source")  # the folded source, traced now
