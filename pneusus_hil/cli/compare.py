"""``pneusus-hil compare``: every controller on one scenario, KPI table, JSON and figures.

Before the first run: the run length, the memory of all runs side by side (with the figures)
and ``--out`` (created, a probe file written) are checked. The KPI table is printed before the
files are written; they are written all or none (a staging directory), so a failure (a full
disk) is one line, exit code 2, and leaves no file of the comparison.

``--bound`` adds the comfort bound (column ``bound``, its files in ``--out``/bound/) and the row
``share_of_achievable_improvement`` = (Wk_passive - Wk) / (Wk_passive - Wk_bound) per
controller; the runs of the comparison are the bound's warm-start candidates, and controllers
the comparison did not run are run for the warm start too. A bound that fails is one line on
stderr and exit code 1, after the comparison is written.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from pneusus_hil.cli.bound import add_bound_options, bound_settings
from pneusus_hil.cli.options import (
    add_format_option,
    add_simulation_options,
    check_output_directory,
    check_run_length,
    choices_epilog,
    controllers_section,
    formats_section,
    parse_duration_s,
    parse_format,
    parse_rate_hz,
    scenarios_section,
)
from pneusus_hil.control.registry import COMPARISON_CONTROLLERS, CONTROLLER_NAMES
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import writing_outputs
from pneusus_hil.sim.comparison import (
    TABLE_KPIS,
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
        description="Run the controllers on one scenario offline, in simulated time; print the "
        "KPI table and write kpis.md, kpis.json and the paper's Figs. 3-9 (one file per "
        "quantity, every controller in its own line style) to --out.",
        epilog=choices_epilog(controllers_section(), scenarios_section(), formats_section()),
    )
    add_simulation_options(parser, "out/compare-SCENARIO-RATEhz")
    parser.add_argument(
        "--controllers",
        default=",".join(COMPARISON_CONTROLLERS),
        help="comma-separated controllers, see the list below (default: the paper's five, "
        f"{','.join(COMPARISON_CONTROLLERS)})",
    )
    add_format_option(parser)
    parser.add_argument(
        "--bound", action="store_true",
        help="add the comfort bound and each controller's share of the achievable improvement",
    )
    add_bound_options(parser)
    parser.set_defaults(func=run, weighting="iso_wk")


def run(arguments: argparse.Namespace) -> int:
    """Execute the comparison; returns the exit code."""
    started = time.perf_counter()
    figure_format = parse_format(arguments.format)
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    scenario = resolve_scenario(arguments.scenario)
    names = [name.strip() for name in arguments.controllers.split(",") if name.strip()]
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("--controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    if not names:
        raise ConfigError("--controllers", arguments.controllers, "name at least one controller")
    settings = bound_settings(arguments) if arguments.bound else None
    check_run_length(duration_s, scenario, rate_hz)
    check_comparison(scenario, names, rate_hz, duration_s, figures=True)
    out_dir = check_output_directory(
        "--out", arguments.out or f"out/compare-{scenario.name}-{rate_hz:g}hz")
    comparison = run_comparison(scenario, names, rate_hz, duration_s, report=print_stderr)
    failure, keys = "", TABLE_KPIS
    if settings is not None:
        failure = _add_bound(comparison, scenario, rate_hz, duration_s, settings, out_dir)
        keys = (*TABLE_KPIS, SHARE_KEY)
    print(f"scenario {scenario.name}, {rate_hz:g} Hz\n")
    print(markdown_table(comparison.kpis, keys), flush=True)
    with writing_outputs("--out", out_dir):
        written = write_comparison(comparison, out_dir, kpi_settings_for(scenario),
                                   figure_format=figure_format)
        if settings is not None and not failure:
            with (out_dir / "kpis.md").open("a") as handle:
                handle.write(f"\n{markdown_table(comparison.kpis, (SHARE_KEY,))}\n\n- "
                             f"`{SHARE_KEY}`: (Wk_passive - Wk) / (Wk_passive - Wk_bound), 0 "
                             "passive, 1 the comfort bound (bound/bound.md)\n")
    print(f"\nwrote {len(written)} files to {out_dir}/ (kpis.md, kpis.json, figures)")
    print(f"wall time {time.perf_counter() - started:.2f} s")
    if failure:
        print(f"pneusus-hil: bound: {failure}", file=sys.stderr)
        return 1
    return 0


SHARE_KEY = "share_of_achievable_improvement"


def _add_bound(comparison, scenario, rate_hz: float, duration_s: float | None, settings,
               out_dir: Path) -> str:
    """Compute the bound, add its column, every controller's share and its run (figures); write
    its files to ``out_dir``/bound/. Returns the failure message ("" on success)."""
    from pneusus_hil.bound.problem import BoundError
    from pneusus_hil.bound.run import compute_bound, write_bound
    from pneusus_hil.sim.closed_loop import RunResult

    shown = list(comparison.kpis)
    try:
        result = compute_bound(scenario, rate_hz, settings, comparison=comparison,
                               duration_s=duration_s, report=print_stderr)
    except BoundError as error:
        return str(error)
    shares = result.shares()
    for name in shown:
        comparison.kpis[name] = {**comparison.kpis[name], SHARE_KEY: shares.get(name, math.nan)}
    comparison.kpis = {name: comparison.kpis[name] for name in shown}
    comparison.runs = {name: comparison.runs[name] for name in shown}
    comparison.kpis["bound"] = {**result.kpis, SHARE_KEY: 1.0}
    comparison.runs["bound"] = RunResult("bound", scenario.name, rate_hz, result.series)
    write_bound(result, out_dir / "bound")
    print_stderr(result.note)
    return ""
