"""A 200-run sweep: the serial loop against the sweep engine on a 2-worker Dask LocalCluster.

    .venv/bin/python benchmarks/sweep_speedup.py [--runs 200] [--workers 2] [--quick]

In one invocation, on the same planned runs (a bump road grid x Monte Carlo valve gain and
sprung mass, passive + skyhook + lqr + cfc, 60 s at 1 kHz: since the loop is compiled a 5 s
run at 500 Hz takes 0.02 s, and a sweep of 4 s of serial work is one the ``sweep`` command
runs in its own process; ``--duration-s 5 --rate-hz 500`` gives the earlier benchmark):

1. the serial loop: :func:`pneusus_hil.sweep.run.run_one` for every run in this process;
2. the engine on a fresh ``LocalCluster`` of ``--workers`` processes with the default
   batching (about 1 s of estimated work per task), with and without the cluster's start-up;
   1 and 2 alternate ``--rounds`` times (the machine is shared: load changes between runs);
3. in the last round, on the now warm cluster, one run per task and then the default
   batching again, to show what batching saves;
4. the cluster's round trip of empty tasks: Dask's own overhead per task.

It checks that every KPI of the cluster runs equals the serial loop's and prints a Markdown
table (README: "Sweeps"). Nothing is written to disk (an in-memory store). Everything
listens on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pneusus_hil.sweep.engine import DaskExecutor, execute
from pneusus_hil.sweep.identity import code_version
from pneusus_hil.sweep.run import run_batch, run_one
from pneusus_hil.sweep.spec import PlannedRun, plan_sweep, sweep_from_mapping
from pneusus_hil.sweep.store import MemoryStore

CONTROLLERS = ["skyhook", "lqr", "cfc"]


def planned_runs(count: int, duration_s: float, rate_hz: float) -> list[PlannedRun]:
    """``count`` runs (a multiple of 4: passive + 3 controllers per scenario)."""
    scenarios = max(1, count // (len(CONTROLLERS) + 1))
    speeds = [5.0, 10.0, 15.0, 20.0, 25.0]
    points = min(len(speeds), scenarios)
    samples = math.ceil(scenarios / points)
    values = {
        "name": "benchmark",
        "controllers": CONTROLLERS,
        "rates_hz": [rate_hz],
        "scenario": {
            "base": "bump", "duration_s": duration_s,
            "road": {"kind": "bump", "amplitude_m": 0.04, "length_m": 3.0, "speed_m_s": 10.0,
                     "start_time_s": 0.2},
            "mass": {"kind": "constant", "value_kg": 550.0},
            "initial_state": {"body_height_m": 0.0, "bellow_pressure_pa": 0.0},
        },
        "grid": {"road.speed_m_s": speeds[:points]},
        "monte_carlo": {"samples": samples, "seed": 7, "axes": {
            "plant.valve_flow_gain_kg_s_v": {"distribution": "uniform", "relative": 0.2},
            "mass.value_kg": {"distribution": "uniform", "low": 450.0, "high": 650.0},
        }},
    }
    spec = sweep_from_mapping(values, None, "benchmark", Path.cwd())
    return plan_sweep(spec, code_version())[:count]


def _same(first: dict[str, float], second: dict[str, float]) -> bool:
    return first.keys() == second.keys() and all(
        first[k] == second[k] or (math.isnan(first[k]) and math.isnan(second[k])) for k in first)


def main() -> int:
    """Run the measurements and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--empty-tasks", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=2,
                        help="serial loop and fresh cluster alternate this many times")
    parser.add_argument("--quick", action="store_true", help="20 runs of 0.5 s (a smoke test)")
    arguments = parser.parse_args()
    if arguments.quick:
        arguments.runs, arguments.duration_s, arguments.empty_tasks = 20, 0.5, 50
        arguments.rounds = 1
    runs = planned_runs(arguments.runs, arguments.duration_s, arguments.rate_hz)
    specs = [run.spec for run in runs]
    version = code_version()
    print(f"{len(specs)} runs of {arguments.duration_s:g} s at {arguments.rate_hz:g} Hz, "
          f"{arguments.workers} workers", file=sys.stderr)

    rounds: list[dict[str, float]] = []
    timings: dict[str, tuple[float, int, float]] = {}
    overhead: list[float] = []
    serial: dict = {}
    for round_index in range(arguments.rounds):
        started = time.perf_counter()
        serial = {spec.key: run_one(spec) for spec in specs}
        serial_s = time.perf_counter() - started
        started = time.perf_counter()
        executor = DaskExecutor(workers=arguments.workers)
        startup_s = time.perf_counter() - started
        last = round_index == arguments.rounds - 1
        try:
            plan = [("batched", 1.0)]
            if last:  # on the now warm cluster: what batching saves
                plan += [("one run per task, warm cluster", 1e-6),
                         ("batched, warm cluster", 1.0)]
            for label, target_s in plan:
                begun = time.perf_counter()
                report = execute(specs, MemoryStore(), executor, version,
                                 batch_target_s=target_s)
                elapsed_s = time.perf_counter() - begun
                assert all(_same(report.records[key].kpis, serial[key].kpis)
                           for key in serial), "the cluster's KPIs differ from the serial loop's"
                timings[label] = (elapsed_s, report.tasks, statistics.mean(report.batch_sizes))
                if label == "batched":
                    rounds.append({"serial_s": serial_s, "startup_s": startup_s,
                                   "runs_s": elapsed_s})
            if last:
                for _ in range(3):
                    begun = time.perf_counter()
                    futures = [executor._client.submit(run_batch, [], None, pure=False)
                               for _ in range(arguments.empty_tasks)]
                    executor._client.gather(futures)
                    overhead.append((time.perf_counter() - begun) / arguments.empty_tasks)
        finally:
            executor.close()
        row = rounds[-1]
        print(f"round {round_index + 1}: serial {row['serial_s']:.1f} s, cluster "
              f"{row['startup_s']:.1f} + {row['runs_s']:.1f} s", file=sys.stderr)
    per_task_ms = 1000.0 * statistics.median(overhead)
    mean_run_s = statistics.mean(record.wall_time_s for record in serial.values())

    print(f"\n{len(specs)} runs ({arguments.duration_s:g} s simulated at {arguments.rate_hz:g} Hz "
          f"each, mean {mean_run_s:.2f} s per run), {arguments.workers}-worker LocalCluster, "
          f"{timings['batched'][1]} tasks of {timings['batched'][2]:.1f} runs; KPIs identical "
          "to the serial loop. Serial loop and a fresh cluster alternate in each round.\n")
    print("| round | serial loop | cluster start-up | cluster runs | speed-up with start-up "
          "| speed-up runs only |")
    print("|---|---:|---:|---:|---:|---:|")
    for index, row in enumerate(rounds, start=1):
        total_s = row["startup_s"] + row["runs_s"]
        print(f"| {index} | {row['serial_s']:.1f} s | {row['startup_s']:.1f} s | "
              f"{row['runs_s']:.1f} s | {row['serial_s'] / total_s:.2f}x | "
              f"{row['serial_s'] / row['runs_s']:.2f}x |")
    with_startup = statistics.median(r["serial_s"] / (r["startup_s"] + r["runs_s"])
                                     for r in rounds)
    print(f"\nmedian speed-up including the cluster's start-up: {with_startup:.2f}x")
    warm_s, warm_tasks, _ = timings["batched, warm cluster"]
    single_s, single_tasks, _ = timings["one run per task, warm cluster"]
    overhead_s = warm_tasks * per_task_ms / 1000.0 / arguments.workers
    print(f"\nWarm cluster: batched ({warm_tasks} tasks) {warm_s:.1f} s, one run per task "
          f"({single_tasks} tasks) {single_s:.1f} s.")
    print(f"Dask overhead per task (round trip of {arguments.empty_tasks} empty tasks, "
          f"median of 3): {per_task_ms:.1f} ms; with the default batching that is "
          f"{overhead_s:.2f} s of {warm_s:.1f} s ({100.0 * overhead_s / warm_s:.1f} %).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
