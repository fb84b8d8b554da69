"""The daemon core in lock-step over a suite's roads: time outside ACTIVE and collapses.

Runs every road of a suite (a TOML file, or ``builtin`` / ``quick``) through
:class:`pneusus_hil.faults.bench.BackToBackBench`: the emulator's plant, the sensor frames on
the wire, the daemon's estimator, supervision, state machine, safety gate and range guard, in
simulated time. Prints, per road x controller x rate, the periods not ACTIVE after the
pre-roll, the Wk RMS of the true body acceleration and the plant's divergence time, then a
summary. What ``suite --sensor-path`` does not show: SAFE episodes and what the supervision does.
The daemon runs with each road's controller parameters (a suite's ``controller`` tables, as the
offline runs).

    .venv/bin/python benchmarks/daemon_roads.py scenarios/suite-robustness.toml \\
        --controllers proposed_road,lqr --rate-hz 500 --jobs 2

With ``--no-preroll`` the plant does not wait for the daemon: it runs from the first frame at
0 V until the daemon engages (its INIT and STANDBY periods count as not ACTIVE), as on a car
whose daemon starts or restarts while it drives.

A measurement, not a test: nothing here asserts a number.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from pneusus_hil.can.frames import DaemonState
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from pneusus_hil.faults.bench import BackToBackBench, BenchSettings, corner_core_settings
from pneusus_hil.suite.definition import RoadCase, load_suite


@dataclass(frozen=True)
class RoadRun:
    """One lock-step run's outcome (periods, m/s^2, s, V)."""

    case: str
    controller: str
    rate_hz: float
    periods: int
    periods_not_active: int
    wk_rms_m_s2: float
    divergence_time_s: float | None
    range_guarded_periods: int
    stuck_reading_periods: int = 0
    valve_total_variation_v: float = float("nan")
    """Sum of |du| of the applied valve voltage over the run (V): the valve's work."""
    error: str = ""


def run_road(job: tuple[RoadCase, str, float, StuckReadingSettings, bool]) -> RoadRun:
    """Run one road with one controller at one rate (never raises: an error is a row)."""
    case, controller, rate_hz, stuck_readings, preroll = job
    try:
        scenario = case.scenario()
        core = corner_core_settings(scenario, controller, rate_hz,
                                    stuck_readings=stuck_readings)
        run = BackToBackBench(scenario, BenchSettings(core=core, preroll=preroll)).run()
    except Exception as error:  # a row, not a stopped measurement
        return RoadRun(case.name, controller, rate_hz, 0, 0, float("nan"), None, 0,
                       error=str(error))
    states = run.series["daemon_state"]
    return RoadRun(
        case.name, controller, rate_hz, len(states),
        int(np.sum(states != int(DaemonState.ACTIVE))),
        float(run.kpis["rms_acceleration_iso_wk_m_s2"]), run.emulator.divergence_time_s,
        run.core.counters.range_guarded_periods, run.core.counters.stuck_reading_periods,
        float(np.sum(np.abs(np.diff(run.series["valve_voltage_v"])))),
    )


def main() -> int:
    """Parse the options, run every job, print a line per run and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite", help="a suite TOML file, or builtin / quick")
    parser.add_argument("--controllers", default="passive,cfc,skyhook,lqr,proposed_road")
    parser.add_argument("--rate-hz", default="500", help="comma-separated rates in Hz")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--stuck-readings", default="",
                        help="[stuck_readings] fields of the daemon, e.g. "
                        "'body_height_time_s = 0.1, wheel_height_time_s = 0.05' "
                        "(default: the daemon's defaults)")
    parser.add_argument("--no-preroll", action="store_true",
                        help="the plant runs from the first frame, not frozen until ACTIVE")
    arguments = parser.parse_args()
    suite = load_suite(arguments.suite)
    controllers = [name for name in arguments.controllers.split(",") if name]
    rates = [float(rate) for rate in arguments.rate_hz.split(",") if rate]
    stuck_readings = StuckReadingSettings.from_table(
        tomllib.loads(arguments.stuck_readings.replace(",", "\n")), "--stuck-readings ")
    jobs = [(case, name, rate, stuck_readings, not arguments.no_preroll)
            for case in suite.cases for name in controllers for rate in rates]
    runs: list[RoadRun] = []
    with ProcessPoolExecutor(max(1, arguments.jobs)) as pool:
        for index, run in enumerate(pool.map(run_road, jobs), start=1):
            runs.append(run)
            collapse = "-" if run.divergence_time_s is None else f"{run.divergence_time_s:.2f} s"
            error = f" ERROR {run.error}" if run.error else ""
            print(f"[{index}/{len(jobs)}] {run.case} {run.controller} @ {run.rate_hz:g} Hz: "
                  f"not ACTIVE {run.periods_not_active}/{run.periods} periods, "
                  f"Wk {run.wk_rms_m_s2:.4f} m/s^2, valve TV {run.valve_total_variation_v:.0f} V, "
                  f"collapse {collapse}, "
                  f"range-guarded {run.range_guarded_periods}, "
                  f"stuck readings {run.stuck_reading_periods}{error}", flush=True)
    collapsed = [run for run in runs if run.divergence_time_s is not None]
    outside = [run for run in runs if run.periods_not_active]
    print(f"{len(runs)} runs: {len(collapsed)} plant collapses "
          f"({', '.join(f'{r.case}/{r.controller}' for r in collapsed) or 'none'}); "
          f"{len(outside)} with periods outside ACTIVE; "
          f"{sum(bool(r.stuck_reading_periods) for r in runs)} with a stuck reading; "
          f"{sum(bool(r.error) for r in runs)} errors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
