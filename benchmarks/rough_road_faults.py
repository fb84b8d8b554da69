"""Faults on rough roads through the daemon core in lock-step: does it come back and stay ACTIVE?

Every combination of plant (paper, physical), ISO 8608 road (B at 30 m/s, C at 20 m/s, D at
30 m/s; 12 s, 550 kg, from rest), fault kind and controller runs through
:class:`pneusus_hil.faults.bench.BackToBackBench` (the emulator's plant, the sensor frames on
the wire and the fault injector, the daemon's estimator, supervision, state machine and safety
gate) with the default ``[daemon]`` settings and the corner's static-pressure reference and
estimator plant, in simulated time. Prints, per run, the share of
the periods from 7 s on in the fault-free run's ACTIVE state, how often the daemon left it, and
the Wk RMS against the same road without a fault; then the runs that did not come back.

    .venv/bin/python benchmarks/rough_road_faults.py --controllers passive,proposed_road,lqr

A measurement, not a test: nothing here asserts a number (README, section "Faults,
supervision and authenticated requests", "Faults on rough roads").
"""

from __future__ import annotations

import argparse
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.faults.bench import BenchSettings, corner_core_settings, run_back_to_back
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import scenario_from_mapping

ROADS: dict[str, dict[str, Any]] = {
    "iso-B-30ms": {"kind": "iso8608", "road_class": "B", "speed_m_s": 30.0, "seed": 5},
    "iso-C-20ms": {"kind": "iso8608", "road_class": "C", "speed_m_s": 20.0, "seed": 3},
    "iso-D-30ms": {"kind": "iso8608", "road_class": "D", "speed_m_s": 30.0, "seed": 4},
}
FAULTS: dict[str, list[dict[str, Any]]] = {
    "none": [],
    "outage 0.5 s": [{"kind": "drop", "start_s": 4.0, "end_s": 4.5}],
    "outage 2 s": [{"kind": "drop", "start_s": 4.0, "end_s": 6.0}],
    "20 % lost": [{"kind": "drop", "start_s": 2.0, "end_s": 10.0, "probability": 0.2}],
    "10 % CRC": [{"kind": "crc_corruption", "start_s": 2.0, "end_s": 10.0,
                  "probability": 0.1}],
    "1 mm noise": [{"kind": "noise", "channel": "body_height_m", "std": 0.001,
                    "start_s": 2.0}],
    "pressure stuck 1 s": [{"kind": "stuck_sensor", "channel": "bellow_pressure_pa",
                            "start_s": 4.0, "end_s": 5.0}],
    "valve flow 50 %": [{"kind": "valve_reduced_flow", "flow_factor": 0.5, "start_s": 3.0}],
    "delay 3 ms": [{"kind": "delay", "delay_s": 0.003, "jitter_s": 0.002, "start_s": 2.0,
                    "end_s": 10.0}],
}
DURATION_S = 12.0
AFTER_S = 7.0
"""From this plant time on the daemon should be ACTIVE again (every fault but the random ones
has ended by 6 s)."""


def _scenario_mapping(plant: str, road: str, fault: str) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "base": "iso8608-c", "duration_s": DURATION_S, "road": ROADS[road],
        "mass": {"kind": "constant", "value_kg": 550.0}, "faults": FAULTS[fault],
    }
    if plant == "physical":
        spec["plant"] = {"model": "physical"}  # starts at its own static equilibrium
    else:
        spec["initial_state"] = {"body_height_m": 0.0, "body_velocity_m_s": 0.0,
                                 "wheel_height_m": 0.0, "wheel_velocity_m_s": 0.0,
                                 "bellow_pressure_pa": 0.0}
    return spec


def run(job: tuple[str, str, str, str, float]) -> dict[str, Any]:
    """One run: the state series, the Wk RMS (m/s^2) and the largest |command| (V)."""
    plant, road, fault, controller, rate_hz = job
    name = f"{plant}-{road}-{fault}"
    scenario = scenario_from_mapping(_scenario_mapping(plant, road, fault), None, name)
    # The daemon as it is configured for the corner (its static-pressure reference and its
    # estimator's plant): CoreSettings' defaults are the paper corner's.
    core = corner_core_settings(scenario, controller, rate_hz)
    bench = run_back_to_back(scenario, BenchSettings(core=core))
    series = bench.series
    kpis = compute_kpis(series, kpi_settings_for(scenario), None)
    return {"plant": plant, "road": road, "fault": fault, "controller": controller,
            "states": np.asarray(series["daemon_state"]).astype(int),
            "time_s": np.asarray(series["time_s"]),
            "wk_m_s2": float(kpis["rms_acceleration_iso_wk_m_s2"]),
            "max_command_v": float(np.max(np.abs(np.asarray(series["valve_voltage_v"]))))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="passive,proposed_road,lqr,skyhook,cfc")
    parser.add_argument("--rate-hz", type=float, default=500.0, choices=(200.0, 500.0, 1000.0))
    parser.add_argument("--jobs", type=int, default=2)
    options = parser.parse_args()
    controllers = [name.strip() for name in options.controllers.split(",") if name.strip()]
    jobs = list(itertools.product(("paper", "physical"), ROADS, FAULTS, controllers,
                                  (options.rate_hz,)))
    print(f"{len(jobs)} runs of {DURATION_S:g} s at {options.rate_hz:g} Hz", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=max(1, options.jobs)) as pool:
        results = list(pool.map(run, jobs))
    active: dict[tuple[str, str, str], tuple[int, float]] = {}
    for result in results:
        if result["fault"] == "none":  # the fault-free run's most frequent state is ACTIVE
            values, counts = np.unique(result["states"], return_counts=True)
            key = (result["plant"], result["road"], result["controller"])
            active[key] = (int(values[np.argmax(counts)]), result["wk_m_s2"])
    not_back = []
    print("| plant | road | fault | controller | ACTIVE from 7 s | left ACTIVE | Wk m/s^2 "
          "(change against no fault) | max \\|u\\| V |")
    print("|---|---|---|---|---:|---:|---:|---:|")
    for result in results:
        code, clean_wk = active[(result["plant"], result["road"], result["controller"])]
        states, time_s = result["states"], result["time_s"]
        share = float(np.mean(states[time_s >= AFTER_S] == code))
        left = int(np.sum((states[1:] != code) & (states[:-1] == code)))
        if share < 1.0 and result["fault"] not in ("20 % lost", "10 % CRC"):
            not_back.append(result)
        change = 100.0 * (result["wk_m_s2"] / clean_wk - 1.0)
        print(f"| {result['plant']} | {result['road']} | {result['fault']} | "
              f"{result['controller']} | {100.0 * share:.1f} % | {left} | "
              f"{result['wk_m_s2']:.3f} ({change:+.0f} %) | {result['max_command_v']:.1f} |")
    print(f"\nruns not ACTIVE all the time from {AFTER_S:g} s on (random-loss faults aside): "
          f"{len(not_back)} of {len(results)}")
    for result in not_back:
        print(f"  {result['plant']} {result['road']} {result['fault']} {result['controller']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
