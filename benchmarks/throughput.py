"""Offline throughput per controller, and the proposed controller's step, before and after.

    .venv/bin/python benchmarks/throughput.py [--tree before=/tmp/before] [--tree after=.]
        [--rounds 3] [--rate-hz 1000] [--steps 10000]

Each ``--tree NAME=PATH`` is a checkout of this repository (default: this one as "after"). For
each round and each tree, in turn (interleaved: the machine is shared, its load changes), a
fresh ``python`` with ``PYTHONPATH=PATH`` measures, on one core:

* **throughput** of every controller on the paper scenario and on the built-in ISO 8608 class C
  road (10 s at ``--rate-hz``), run the way a sweep runs one (``pneusus_hil.sweep.run.run_one``:
  build the scenario and the controller, simulate, compute the KPIs): simulated seconds per
  wall-clock second (and per CPU second of the process). As in a sweep worker, which imports
  once and runs many, every controller first runs 0.05 s of each scenario untimed
  (``--no-warm-up`` times each run cold, as earlier versions of this benchmark did: the first
  LQR run then carried python-control's import, about 0.5 s of a 0.75 s run). Each worker
  process gets the environment a Dask nanny gives a sweep worker (one BLAS thread);
* the **proposed controller's step** at ``--rate-hz`` on the measurements of a paper-scenario run:
  every ``step`` timed on its own with ``perf_counter_ns``, beside a bare loop of the same length
  that times nothing between the two clock reads over the same measurements; the median of
  each, and their difference, the step's cost.

Printed: the load average around each round, then Markdown tables of the medians over the
rounds and the speed-up of each tree against the first. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

SCENARIOS = ("paper", "iso8608-c")


def _worker(rate_hz: float, steps: int, warm_up: bool = True) -> dict[str, object]:
    """One round in this process (the tree is whatever ``pneusus_hil`` imports); with
    ``warm_up`` every controller first runs 0.05 s of each scenario, untimed."""
    import pneusus_hil
    from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
    from pneusus_hil.sim.closed_loop import FullStateMeasurement, run_closed_loop
    from pneusus_hil.sim.scenario import paper_scenario
    from pneusus_hil.sweep.run import RunSpec, run_one

    if warm_up:
        # What a sweep worker pays once, not per run: the imports behind each controller (LQR's
        # python-control takes about 0.5 s) and the plant's compiled period. Without this the
        # first run of each kind carries them and its throughput is the import's, not the loop's.
        for scenario in SCENARIOS:
            for controller in CONTROLLER_NAMES:
                run_one(RunSpec(key="warm-up", scenario={"base": scenario, "duration_s": 0.05},
                                controller=controller, rate_hz=rate_hz, name=scenario))
    throughput: dict[str, dict[str, float]] = {}
    for scenario in SCENARIOS:
        for controller in CONTROLLER_NAMES:
            if controller == "proposed_paper_literal":
                continue  # diverges within 0.1 s: no throughput to speak of
            spec = RunSpec(key="benchmark", scenario={"base": scenario}, controller=controller,
                           rate_hz=rate_hz, name=scenario)
            wall, cpu = time.perf_counter(), time.process_time()
            record = run_one(spec)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            simulated = record.kpis.get("duration_s", float("nan"))
            throughput[f"{scenario}/{controller}"] = {
                "wall_s": wall, "cpu_s": cpu, "simulated_s": simulated,
                "per_wall": simulated / wall, "per_cpu": simulated / cpu,
                "status": record.status}

    # The proposed step on the measurements of a paper run.
    scenario = paper_scenario()
    controller = make_controller("proposed", scenario.controller, rate_hz)
    run = run_closed_loop(scenario, controller, rate_hz, duration_s=steps / rate_hz)
    plant_path = FullStateMeasurement()
    from plant_emulator.stepper import PlantStepper

    plant = PlantStepper(scenario, 1.0 / rate_hz).plant
    series = run.series
    measurements = [
        plant_path.measure(float(t), tuple(float(series[name][i]) for name in (
            "body_height_m", "body_velocity_m_s", "wheel_height_m", "wheel_velocity_m_s",
            "bellow_pressure_pa")), plant)
        for i, t in enumerate(series["time_s"])
    ]
    times = [float(t) for t in series["time_s"]]
    clock = time.perf_counter_ns
    controller.reset()
    step = controller.step
    step_ns = []
    for t_s, measurement in zip(times, measurements, strict=True):
        start = clock()
        step(t_s, measurement)
        step_ns.append(clock() - start)
    bare_ns = []
    for _t_s, _measurement in zip(times, measurements, strict=True):
        start = clock()
        bare_ns.append(clock() - start)
    return {
        "tree": str(Path(pneusus_hil.__file__).resolve().parents[1]),
        "throughput": throughput,
        "step_median_us": statistics.median(step_ns) / 1e3,
        "bare_median_us": statistics.median(bare_ns) / 1e3,
        "steps": len(step_ns),
    }


def _sweep_worker_environment() -> dict[str, str]:
    """The variables a Dask nanny sets before it starts a sweep worker (its config's
    ``distributed.nanny.pre-spawn-environ``: one BLAS / OpenMP thread, and a malloc trim
    threshold). Without them each run here also burnt about 0.11 s of CPU in BLAS threads
    spinning on the other core, which a sweep worker does not."""
    import dask
    import distributed  # noqa: F401  (registers the distributed config defaults)

    values = dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {}
    return {str(name): str(value) for name, value in values.items()}


def _load() -> str:
    return "/".join(f"{value:.2f}" for value in os.getloadavg())


def main() -> int:
    """Interleave the trees' rounds and print the medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", action="append", default=[],
                        help="NAME=PATH of a checkout (repeatable; default after=this one)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--steps", type=int, default=10000)
    parser.add_argument("--no-warm-up", action="store_true",
                        help="time each run cold, imports and compilation included (the "
                             "measurement of earlier versions of this benchmark)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.worker:
        print(json.dumps(_worker(arguments.rate_hz, arguments.steps,
                                 warm_up=not arguments.no_warm_up)))
        return 0
    trees = [tree.split("=", 1) for tree in arguments.tree] or [
        ["after", str(Path(__file__).resolve().parents[1])]]
    results: dict[str, list[dict]] = {name: [] for name, _ in trees}
    print(f"{os.cpu_count()} cores; load average (1/5/15 min) at the start {_load()}")
    for round_index in range(arguments.rounds):
        for name, path in trees:
            environment = {**os.environ, **_sweep_worker_environment(),
                           "PYTHONPATH": str(Path(path).resolve())}
            before = _load()
            output = subprocess.run(
                [sys.executable, __file__, "--worker", "--rate-hz", str(arguments.rate_hz),
                 "--steps", str(arguments.steps),
                 *(["--no-warm-up"] if arguments.no_warm_up else [])],
                env=environment, capture_output=True, text=True, check=True).stdout
            result = json.loads(output.strip().splitlines()[-1])
            results[name].append(result)
            print(f"round {round_index + 1} {name} ({result['tree']}): load {before} -> "
                  f"{_load()}, proposed step {result['step_median_us']:.2f} us median, bare "
                  f"{result['bare_median_us']:.2f} us", flush=True)
    first = trees[0][0]
    keys = list(results[first][0]["throughput"])

    def median(name: str, key: str, field: str) -> float:
        return statistics.median(r["throughput"][key][field] for r in results[name])

    print()
    header = " | ".join(f"{name} sim s / wall s (CPU s)" for name, _ in trees)
    ratios = " | ".join(f"{name} / {first}" for name, _ in trees[1:])
    print(f"| run | {header} | {ratios} |")
    print("|---|" + "---:|" * (len(trees) + len(trees) - 1))
    for key in keys:
        cells = [f"{median(n, key, 'per_wall'):.1f} ({median(n, key, 'per_cpu'):.1f})"
                 for n, _ in trees]
        speedups = [f"{median(n, key, 'per_wall') / median(first, key, 'per_wall'):.2f}x "
                    f"({median(n, key, 'per_cpu') / median(first, key, 'per_cpu'):.2f}x)"
                    for n, _ in trees[1:]]
        print(f"| {key} | {' | '.join(cells)} | {' | '.join(speedups)} |")
    print()
    print("| tree | proposed step median us | bare loop median us | step - bare us |")
    print("|---|---:|---:|---:|")
    for name, _ in trees:
        step = statistics.median(r["step_median_us"] for r in results[name])
        bare = statistics.median(r["bare_median_us"] for r in results[name])
        print(f"| {name} | {step:.2f} | {bare:.2f} | {step - bare:.2f} |")
    print(f"\nload average at the end {_load()}; {arguments.rounds} rounds, medians over rounds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
