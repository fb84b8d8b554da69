"""Microseconds per call of the paper plant's scalar right-hand side (``QuarterCar.derivative``).

    .venv/bin/python benchmarks/paper_plant_derivative.py [--calls 200000] [--rounds 7]

The RK4 stepper calls it four times per substep from pure Python, so a closed loop's cost is
mostly this call. Prints the median and the minimum over the rounds for the paper scenario (sine
road, sine mass, p(t)) and the ISO 8608 class C road (an interpolated table), and the ISO road's
own height + velocity evaluation. A measurement, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import statistics
import timeit

from plant_emulator.model import QuarterCar
from pneusus_hil.sim.scenario import iso8608_scenario, paper_scenario

STATE = (0.01, 0.1, 0.002, -0.3, 2e4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200_000)
    parser.add_argument("--rounds", type=int, default=7)
    arguments = parser.parse_args()
    print("| scenario | median us per call | min us per call |")
    print("|---|---:|---:|")
    for scenario in (paper_scenario(), iso8608_scenario()):
        plant = QuarterCar(scenario.plant, scenario.road, scenario.mass)

        def call(plant: QuarterCar = plant) -> None:
            plant.derivative(0.37, STATE, 3.2)

        times = [timeit.timeit(call, number=arguments.calls) / arguments.calls * 1e6
                 for _ in range(arguments.rounds)]
        print(f"| {scenario.name} | {statistics.median(times):.3f} | {min(times):.3f} |")
    road = iso8608_scenario().road

    def evaluate_road() -> None:
        road.height_m(0.37)
        road.velocity_m_s(0.37)

    times = [timeit.timeit(evaluate_road, number=arguments.calls) / arguments.calls * 1e6
             for _ in range(arguments.rounds)]
    print(f"| ISO road height + velocity only | {statistics.median(times):.3f} | "
          f"{min(times):.3f} |")


if __name__ == "__main__":
    main()
