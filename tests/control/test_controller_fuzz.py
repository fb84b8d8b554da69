"""Every registered controller, stepped on random and hostile measurements, never raises and
never asks for a command outside the valve's range or a non-finite one.

The daemon's safety gate would catch such a command; this checks that the controllers do not
rely on it. The measurements mix plausible states with the values a broken path could deliver
(infinities, NaN, 1e300, denormals, a zero, negative or infinite sprung mass), and some runs
restart bumplessly half-way on such a measurement. A step whose arithmetic fails must say so
(``valid`` False) with 0 V; the test then resets the controller, as the daemon does.
"""

from __future__ import annotations

import math
import random

import pytest

from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller

VALVE_BOUND_V = 10.0
SPECIAL_VALUES = (0.0, 1e-300, -1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan, 0.3, -0.3,
                  5.0, -5.0, 1e6, -1e6)
SPECIAL_MASSES_KG = (0.0, math.nan, -1.0, 1e-6, 550.0, 1e9, math.inf)
RUNS_PER_RATE = 8
STEPS = 300


def _plausible(generator: random.Random) -> Measurement:
    return Measurement(
        generator.gauss(0.0, 0.03), generator.gauss(0.0, 0.3), generator.gauss(0.0, 0.03),
        generator.gauss(0.0, 1.0), generator.gauss(0.0, 1e5),
        generator.choice((0.0, 550.0, generator.uniform(300.0, 900.0))))


def _hostile(generator: random.Random) -> Measurement:
    values = [generator.choice(SPECIAL_VALUES) if generator.random() < 0.5
              else generator.gauss(0.0, 10.0 ** generator.uniform(-3.0, 3.0))
              for _ in range(5)]
    return Measurement(*values, generator.choice(SPECIAL_MASSES_KG))


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("rate_hz", [200.0, 500.0, 1000.0])
def test_no_measurement_makes_a_controller_raise_or_leave_the_valve_range(
    name: str, rate_hz: float,
) -> None:
    parameters = ControllerParameters()
    for run in range(RUNS_PER_RATE):
        generator = random.Random(f"{name}-{rate_hz}-{run}")
        controller = make_controller(name, parameters, rate_hz)
        controller.reset()
        hostile_share = 0.0 if run % 3 == 0 else 0.2
        for step in range(STEPS):
            measurement = (_hostile(generator) if generator.random() < hostile_share
                           else _plausible(generator))
            if step == STEPS // 2 and run % 2:
                controller.reset(measurement, generator.uniform(-VALVE_BOUND_V, VALVE_BOUND_V),
                                 5000.0)
            output = controller.step(step / rate_hz, measurement)
            voltage_v = output.valve_voltage_v
            where = f"{name} at {rate_hz:g} Hz, run {run}, step {step}, {measurement}"
            assert isinstance(voltage_v, float) and math.isfinite(voltage_v), where
            assert -VALVE_BOUND_V <= voltage_v <= VALVE_BOUND_V, where
            if not output.valid:
                assert voltage_v == 0.0, where
                controller.reset()
