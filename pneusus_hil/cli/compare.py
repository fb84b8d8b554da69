"""``pneusus-hil compare``: every controller on one scenario, KPI table, JSON and figures.

Before the first run: the run length, the memory of all runs side by side (with the figures)
and ``--out`` (created, a probe file written) are checked. The KPI table is printed before the
files are written; they are written all or none (a staging directory), so a failure (a full
disk) is one line, exit code 2, and leaves no file of the comparison.
"""

from __future__ import annotations

import argparse
import time

from pneusus_hil.cli.options import (
    add_simulation_options,
    check_output_directory,
    check_run_length,
    parse_duration_s,
    parse_rate_hz,
)
from pneusus_hil.control.registry import COMPARISON_CONTROLLERS, CONTROLLER_NAMES
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import writing_outputs
from pneusus_hil.sim.comparison import (
    check_comparison,
    kpi_settings_for,
    markdown_table,
    print_stderr,
    run_comparison,
    write_comparison,
)
from pneusus_hil.sim.scenario import resolve_scenario


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` parser."""
    parser = subparsers.add_parser(
        "compare",
        help="run all controllers on one scenario and compare their KPIs",
        description="Run the controllers on one scenario; print the KPI table and write "
        "kpis.md, kpis.json and the paper's figures (PNG) to --out.",
    )
    add_simulation_options(parser)
    parser.add_argument(
        "--controllers",
        default=",".join(COMPARISON_CONTROLLERS),
        help="comma-separated controllers (default: the paper's five)",
    )
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Execute the comparison; returns the exit code."""
    started = time.perf_counter()
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    scenario = resolve_scenario(arguments.scenario)
    names = [name.strip() for name in arguments.controllers.split(",") if name.strip()]
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("--controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    if not names:
        raise ConfigError("--controllers", arguments.controllers, "name at least one controller")
    check_run_length(duration_s, scenario, rate_hz)
    check_comparison(scenario, names, rate_hz, duration_s, figures=True)
    out_dir = check_output_directory(
        "--out", arguments.out or f"out/compare-{scenario.name}-{rate_hz:g}hz")
    comparison = run_comparison(scenario, names, rate_hz, duration_s, report=print_stderr)
    print(f"scenario {scenario.name}, {rate_hz:g} Hz\n")
    print(markdown_table(comparison.kpis), flush=True)
    with writing_outputs("--out", out_dir):
        written = write_comparison(comparison, out_dir, kpi_settings_for(scenario))
    print(f"\nwrote {len(written)} files to {out_dir}/ (kpis.md, kpis.json, figures)")
    print(f"wall time {time.perf_counter() - started:.2f} s")
    return 0
