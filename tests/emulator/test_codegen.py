"""The compiled paper-plant period equals the traced code bit for bit (one model, two speeds)."""

from __future__ import annotations

import math
import random
import re

import pytest

from plant_emulator.codegen import TRACING_OPS, Tracer
from plant_emulator.integrator import rk4_hold
from plant_emulator.model import QuarterCar
from plant_emulator.profiles import StepMass
from pneusus_hil.sim.scenario import bump_scenario, iso8608_scenario, paper_scenario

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
        expected = (*expected_state, outputs.road_height_m, outputs.sprung_mass_kg,
                    outputs.body_acceleration_m_s2, outputs.relative_suspension_deflection,
                    outputs.relative_tire_force)
        assert period(t_s, *state, voltage) == expected


def test_the_road_and_load_are_evaluated_once_per_distinct_time() -> None:
    scenario = SCENARIOS["paper"]
    source = QuarterCar(scenario.plant, scenario.road, scenario.mass).period_function(
        1e-3, 1).source
    # Three times (t, t + h/2, t + h), three functions of time each (road, its rate, load).
    assert len(re.findall(r"_c\d+\(", source)) == 9
    assert len(re.findall(r"_c\d+\(t_s\)", source)) == 3


def test_traced_values_have_no_truth_value() -> None:
    tracer = Tracer()
    x = tracer.argument("x")
    with pytest.raises(TypeError):
        bool(x < 1.0)
    f = tracer.compile("f", (TRACING_OPS.fmax(x, 0.5) * 2.0, TRACING_OPS.sqrt(x), -x))
    assert f(4.0) == (8.0, 2.0, -4.0)
    assert f(0.25) == (1.0, 0.5, -0.25)
    assert math.isnan(f(math.nan)[0]) is False  # fmax(nan, 0.5) is 0.5, as SCALAR_OPS' fmax
