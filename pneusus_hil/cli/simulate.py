"""``pneusus-hil simulate``: one controller on one scenario; writes the time series as CSV."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.cli.options import add_simulation_options, parse_duration_s, parse_rate_hz
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import (
    format_value,
    kpi_settings_for,
    print_stderr,
    write_series_csv,
)
from pneusus_hil.sim.scenario import resolve_scenario

_PROGRESS_ABOVE_STEPS = 20000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` parser."""
    parser = subparsers.add_parser(
        "simulate",
        help="run one controller on one scenario and write its time series as CSV",
    )
    parser.add_argument(
        "--controller", default="proposed", help="controller name (default: proposed)"
    )
    add_simulation_options(parser)
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Execute the simulation; returns the exit code."""
    started = time.perf_counter()
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    scenario = resolve_scenario(arguments.scenario)
    controller = make_controller(arguments.controller, scenario.controller, rate_hz)
    steps = (duration_s or scenario.duration_s) * rate_hz

    def progress(fraction: float) -> None:
        print_stderr(f"  {100.0 * fraction:5.1f} %")

    result = run_closed_loop(
        scenario,
        controller,
        rate_hz,
        duration_s=duration_s,
        progress=progress if steps > _PROGRESS_ABOVE_STEPS else None,
    )
    out_dir = Path(arguments.out or f"out/simulate-{scenario.name}-{controller.name}")
    csv_path = write_series_csv(result, out_dir / f"{controller.name}.csv")
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    (out_dir / f"{controller.name}-kpis.json").write_text(
        json.dumps({k: (None if v != v else v) for k, v in kpis.items()}, indent=2) + "\n"
    )
    if result.divergence_time_s is not None:
        print(
            f"{controller.name} diverged at t = {result.divergence_time_s:.4f} s "
            f"({result.divergence_reason}); the series ends there"
        )
    width = max(len(key) for key in kpis)
    for key, value in kpis.items():
        print(f"{key:<{width}}  {format_value(value)}")
    print(f"wrote {csv_path}")
    print(f"wall time {time.perf_counter() - started:.2f} s")
    return 0
