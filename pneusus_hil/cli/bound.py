"""``pneusus-hil bound``: the comfort bound of a scenario (the best ride found with full preview).

Runs the registered controllers for the warm start, solves the optimal control problem of
:mod:`pneusus_hil.bound.problem`, replays the optimal command through the emulator's plant and
writes ``bound.csv``, ``bound.json``, ``bound.md`` and ``bound.png`` to ``--out``. Progress goes
to stderr, the tables to stdout. A solver failure or the time limit is one line on stderr and
exit code 1: no number is presented as a bound then.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pneusus_hil.cli.options import (
    SCENARIO_HELP,
    choices_epilog,
    controllers_section,
    parse_duration_s,
    parse_rate_hz,
    scenarios_section,
)
from pneusus_hil.errors import ConfigError

if TYPE_CHECKING:
    from pneusus_hil.bound.problem import BoundSettings

DEFAULT_RATE_HZ = "200"
CONSTRAINTS = ("rsd", "rtf")
WEIGHTINGS = ("iso_wk", "paper_w")


def add_bound_options(parser: argparse.ArgumentParser) -> None:
    """Options of the optimal control problem shared by ``bound``, ``sizing``, ``compare`` and
    ``suite``: --constrain, --time-limit-s, --bound-compile."""
    parser.add_argument(
        "--constrain", default="",
        help="comma-separated extra constraints of the bound: rsd (|RSD| <= 1 after 0.1 s), "
        "rtf (|RTF| <= 1, the wheel keeps contact) (default: none)",
    )
    parser.add_argument(
        "--time-limit-s", default="300",
        help="IPOPT's wall-time limit per bound in s; hitting it gives no bound (default: 300)",
    )
    parser.add_argument(
        "--bound-compile", default="auto", choices=("auto", "yes", "no"),
        help="compile the plant's interval map to C: yes, no, or auto (if a C compiler works) "
        "(default: auto)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bound`` parser."""
    parser = subparsers.add_parser(
        "bound",
        help="the comfort bound: the best ride found with full preview of road and load",
        description="Solve a finite-horizon optimal control problem over the scenario with full "
        "knowledge of road and load (it bounds every causal controller; a local optimum of a "
        "non-convex problem, an estimate of the limit, not a proof), warm-started from the best "
        "controller; replay it through the emulator's plant and write bound.csv, bound.json, "
        "bound.md and bound.png to --out. Exit 1 when the solver gives no bound.",
        epilog=choices_epilog(controllers_section(), scenarios_section()),
    )
    parser.add_argument("--scenario", default="paper", help=SCENARIO_HELP)
    parser.add_argument("--rate-hz", default=DEFAULT_RATE_HZ,
                        help=f"control rate in Hz (default: {DEFAULT_RATE_HZ})")
    parser.add_argument("--duration-s", default=None,
                        help="simulated time in s (default: the scenario's)")
    parser.add_argument("--out", default=None, help="output directory (default: out/bound-NAME)")
    parser.add_argument(
        "--weighting", default="iso_wk", choices=WEIGHTINGS,
        help="comfort weighting of the cost: iso_wk (ISO 2631-1 Wk, the KPI's) or paper_w (the "
        "paper's W(s)) (default: iso_wk)",
    )
    parser.add_argument(
        "--controllers", default=None,
        help="comma-separated controllers run for the warm start, see the list below; passive "
        "always runs (default: every registered controller but proposed_paper_literal)",
    )
    add_bound_options(parser)
    parser.set_defaults(func=run)


def bound_settings(arguments: argparse.Namespace) -> BoundSettings:
    """The :class:`~pneusus_hil.bound.problem.BoundSettings` of the parsed options."""
    from pneusus_hil.bound.problem import BoundSettings

    names = [part.strip() for part in (arguments.constrain or "").split(",") if part.strip()]
    for name in names:
        if name not in CONSTRAINTS:
            raise ConfigError("--constrain", name, f"allowed: {', '.join(CONSTRAINTS)}")
    try:
        limit_s = float(arguments.time_limit_s)
    except ValueError:
        raise ConfigError("--time-limit-s", arguments.time_limit_s, "must be a number") from None
    if not (math.isfinite(limit_s) and 0.0 < limit_s <= 86400.0):
        raise ConfigError("--time-limit-s", arguments.time_limit_s, "allowed: > 0 and <= 86400")
    return BoundSettings(
        weighting=getattr(arguments, "weighting", "iso_wk"),
        constrain_rsd="rsd" in names,
        constrain_rtf="rtf" in names,
        time_limit_s=limit_s,
        compile=arguments.bound_compile,
    )


def controller_list(text: str | None) -> list[str] | None:
    """Controllers named on the command line (None: the default)."""
    from pneusus_hil.control.registry import CONTROLLER_NAMES

    if text is None:
        return None
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ConfigError("--controllers", text, "name at least one controller")
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("--controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    return names


def fail(message: str) -> int:
    """One line on stderr, exit code 1 (the solver gave no bound)."""
    print(f"pneusus-hil: bound: {message}", file=sys.stderr)
    return 1


def run(arguments: argparse.Namespace) -> int:
    """Compute, print and write the bound; returns the exit code."""
    from pneusus_hil.bound.problem import BoundError
    from pneusus_hil.bound.run import (
        compute_bound,
        result_table,
        share_table,
        statistics_line,
        write_bound,
    )
    from pneusus_hil.sim.comparison import print_stderr
    from pneusus_hil.sim.scenario import resolve_scenario

    started = time.perf_counter()
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    settings = bound_settings(arguments)
    controllers = controller_list(arguments.controllers)
    scenario = resolve_scenario(arguments.scenario)
    out_dir = Path(arguments.out or f"out/bound-{scenario.name}-{rate_hz:g}hz")
    try:
        result = compute_bound(scenario, rate_hz, settings, controllers, duration_s=duration_s,
                               report=print_stderr)
    except BoundError as error:
        return fail(str(error))
    written = write_bound(result, out_dir)
    constraints = [name for name, on in (("|RSD| <= 1", settings.constrain_rsd),
                                         ("|RTF| <= 1", settings.constrain_rtf)) if on]
    print(f"comfort bound, scenario {scenario.name}, {rate_hz:g} Hz, u_B "
          f"{result.voltage_bound_v:g} V"
          + (f", {', '.join(constraints)}" if constraints else ""))
    print(f"{result.note}\n")
    print(result_table(result))
    print()
    print(share_table(result))
    print(f"\n{statistics_line(result)}")
    print(f"wrote {len(written)} files to {out_dir}/: " + ", ".join(p.name for p in written))
    print(f"wall time {time.perf_counter() - started:.1f} s")
    return 0
