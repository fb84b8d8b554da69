"""Controllers against a dead time in the command path: Wk change against passive and divergence.

Every road of a suite (a TOML file or a built-in suite's name such as ``builtin``,
``builtin-physical`` or ``quick``; ``--roads PREFIX,...`` keeps the roads whose names start
so) runs offline on the true states with the valve command applied ``--delays-ms`` later (a
FIFO of whole control periods ahead of the valve, the ``actuator`` hook of
:func:`pneusus_hil.sim.closed_loop.run_closed_loop`): what a slower bus, a busy ECU or a
valve driver with its own latency adds to the loop. Passive commands 0 V and is the reference
without delay. Prints per controller and delay the mean and worst Wk change against passive
over the roads and the roads that diverged.

    .venv/bin/python benchmarks/actuator_delay.py builtin --rate-hz 500 --delays-ms 0,4,10,20 \\
        --roads iso8608-B-20,iso8608-C-20,iso8608-D-30,bump-5cm,paper --jobs 2

A measurement, not a test: nothing here asserts a number.
"""

from __future__ import annotations

import argparse
import collections
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import FullStateMeasurement, run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.suite.definition import RoadCase, load_suite

COMFORT = "rms_acceleration_iso_wk_m_s2"


def run_delayed(job: tuple[RoadCase, str, float, int]) -> tuple[str, str, int, float, bool]:
    """(road, controller, delay in periods, Wk RMS in m/s^2, diverged) of one run."""
    case, controller, rate_hz, periods = job
    scenario = case.scenario()
    queue = collections.deque([0.0] * periods)

    def delayed(voltage_v: float) -> float:
        if not periods:
            return voltage_v
        queue.append(voltage_v)
        return queue.popleft()

    run = run_closed_loop(scenario, make_controller(controller, scenario.controller, rate_hz),
                          rate_hz, FullStateMeasurement(), actuator=delayed)
    kpis = compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)
    return case.name, controller, periods, kpis[COMFORT], run.divergence_time_s is not None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite", help="a suite TOML file or a built-in suite's name")
    parser.add_argument("--controllers", default="proposed_road,lqr,skyhook,cfc")
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--delays-ms", default="0,4,10,20", help="comma-separated dead times")
    parser.add_argument("--roads", default="", help="comma-separated road-name prefixes")
    parser.add_argument("--jobs", type=int, default=1)
    arguments = parser.parse_args(argv)
    definition = load_suite(arguments.suite)
    prefixes = tuple(name for name in arguments.roads.split(",") if name)
    cases = [case for case in definition.cases if not prefixes or case.name.startswith(prefixes)]
    controllers = [name for name in arguments.controllers.split(",") if name]
    delays = sorted({round(float(text) * 1e-3 * arguments.rate_hz)
                     for text in arguments.delays_ms.split(",")})
    jobs = [(case, "passive", arguments.rate_hz, 0) for case in cases] + [
        (case, name, arguments.rate_hz, periods)
        for periods in delays for name in controllers for case in cases]
    with ProcessPoolExecutor(max_workers=max(1, arguments.jobs)) as pool:
        results = list(pool.map(run_delayed, jobs, chunksize=4))
    passive = {road: wk for road, name, _, wk, _ in results if name == "passive"}
    print(f"{len(cases)} roads at {arguments.rate_hz:g} Hz; Wk change against passive")
    for periods in delays:
        for name in controllers:
            rows = [(road, wk, diverged) for road, who, p, wk, diverged in results
                    if who == name and p == periods]
            changes = [(100.0 * (wk / passive[road] - 1.0), road) for road, wk, _ in rows]
            worst, worst_road = max(changes)
            diverged = [road for road, _, flag in rows if flag]
            print(f"delay {1e3 * periods / arguments.rate_hz:5.1f} ms  {name:14s} "
                  f"mean {np.mean([c for c, _ in changes]):+7.1f} %  worst {worst:+7.1f} % "
                  f"({worst_road})  diverged: {', '.join(diverged) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
