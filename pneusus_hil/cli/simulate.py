"""``pneusus-hil simulate``: one controller on one scenario; writes the time series as CSV.

``--out`` is checked (created, a probe file written) before the run; the CSV and the KPI JSON
are written together through a staging directory, so a failure (a full disk) is one line,
exit code 2, and leaves neither file. The KPIs are printed before the files are written.
"""

from __future__ import annotations

import argparse
import time

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.cli.options import (
    add_simulation_options,
    check_output_directory,
    check_run_length,
    choices_epilog,
    controllers_section,
    parse_duration_s,
    parse_rate_hz,
    scenarios_section,
)
from pneusus_hil.control.registry import make_controller
from pneusus_hil.files import final_paths, staged_directory, writing_outputs
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import (
    check_comparison,
    format_value,
    kpi_settings_for,
    print_stderr,
    write_kpis_json,
    write_series_csv,
)
from pneusus_hil.sim.scenario import resolve_scenario

_PROGRESS_ABOVE_STEPS = 20000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` parser."""
    parser = subparsers.add_parser(
        "simulate",
        help="run one controller on one scenario and write its time series as CSV",
        description="Run one controller on one scenario offline, in simulated time (the plant "
        "model and the controller in this process, no bus). Prints the KPIs, then writes the "
        "time series as CSV (SI units in the column names) and the KPIs as JSON to --out. "
        "Use compare for every controller side by side with the paper's figures.",
        epilog=choices_epilog(controllers_section(), scenarios_section()),
    )
    parser.add_argument(
        "--controller", default="proposed",
        help="controller name, see the list below (default: proposed)"
    )
    add_simulation_options(parser, "out/simulate-SCENARIO-CONTROLLER")
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Execute the simulation; returns the exit code."""
    started = time.perf_counter()
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    scenario = resolve_scenario(arguments.scenario)
    controller = make_controller(arguments.controller, scenario.controller, rate_hz)
    steps = check_run_length(duration_s, scenario, rate_hz) * rate_hz
    check_comparison(scenario, [controller.name], rate_hz, duration_s)
    option_out = arguments.out or f"out/simulate-{scenario.name}-{controller.name}"
    out_dir = check_output_directory("--out", option_out)

    def progress(fraction: float) -> None:
        print_stderr(f"  {100.0 * fraction:5.1f} %")

    result = run_closed_loop(
        scenario,
        controller,
        rate_hz,
        duration_s=duration_s,
        progress=progress if steps > _PROGRESS_ABOVE_STEPS else None,
    )
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    if result.divergence_time_s is not None:
        print(
            f"{controller.name} diverged at t = {result.divergence_time_s:.4f} s "
            f"({result.divergence_reason}); the series ends there"
        )
    width = max(len(key) for key in kpis)
    for key, value in kpis.items():
        print(f"{key:<{width}}  {format_value(value)}", flush=True)
    with writing_outputs("--out", out_dir), staged_directory(out_dir) as staging:
        csv_path = write_series_csv(result, staging / f"{controller.name}.csv")
        write_kpis_json(kpis, staging / f"{controller.name}-kpis.json")
    print(f"wrote {final_paths([csv_path], staging, out_dir)[0]}")
    print(f"wall time {time.perf_counter() - started:.2f} s")
    return 0
