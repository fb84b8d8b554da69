"""``pneusus-hil sizing``: the comfort bound and the controllers as the valve grows.

For every valve flow gain (and voltage limit) the plant and the controllers get that valve, every
controller runs and the bound is computed; prints a table, writes ``sizing.md``,
``sizing.json`` and ``sizing.png`` (Wk RMS against valve flow gain, passive as a line) to
``--out`` and says at which gain the best controller and the bound first reach -50 % against
passive. A point whose bound fails keeps its controllers and shows no bound.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from pneusus_hil.cli.bound import DEFAULT_RATE_HZ, add_bound_options, bound_settings
from pneusus_hil.cli.options import (
    choices_epilog,
    controllers_section,
    parse_duration_s,
    parse_rate_hz,
    scenarios_section,
)
from pneusus_hil.errors import ConfigError

TARGET_CHANGE = -0.5


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sizing`` parser."""
    parser = subparsers.add_parser(
        "sizing",
        help="the comfort bound and the best controllers against the valve's flow gain",
        description="Sweep the valve flow gain (and voltage limit) in the plant and in the "
        "controllers; run every controller and the comfort bound at each point; write a table "
        "and a plot of Wk RMS against valve flow gain to --out.",
        epilog=choices_epilog(controllers_section(), scenarios_section()),
    )
    parser.add_argument("--scenario", default="iso8608-c",
                        help="built-in scenario (paper, iso8608-c, bump: see below) or a scenario "
                        "TOML file (default: iso8608-c)")
    parser.add_argument("--valve-flow-gain", required=True,
                        help="comma-separated valve flow gains in kg/(s V), e.g. "
                        "0.0015,0.003,0.006 (required)")
    parser.add_argument("--valve-voltage-limit", default=None,
                        help="comma-separated voltage limits u_B in V (default: the scenario's)")
    parser.add_argument(
        "--controllers", default=None,
        help="comma-separated controllers to run and show, see the list below; the best one per "
        "point is chosen from the data (default: every registered controller but "
        "proposed_paper_literal)",
    )
    parser.add_argument("--rate-hz", default=DEFAULT_RATE_HZ,
                        help=f"control rate in Hz (default: {DEFAULT_RATE_HZ})")
    parser.add_argument("--duration-s", default=None,
                        help="simulated time in s (default: the scenario's)")
    parser.add_argument("--out", default=None, help="output directory (default: out/sizing-NAME)")
    add_bound_options(parser)
    parser.set_defaults(func=run, weighting="iso_wk")


def _numbers(option: str, text: str, low: float, high: float) -> list[float]:
    values = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            value = float(part)
        except ValueError:
            raise ConfigError(option, part, "must be a number") from None
        if not (math.isfinite(value) and low < value <= high):
            raise ConfigError(option, part, f"allowed: > {low:g} and <= {high:g}")
        values.append(value)
    if not values:
        raise ConfigError(option, text, "give at least one value")
    return list(dict.fromkeys(values))


def _gain_phrase(gain: float, how: str) -> str:
    if how == "never":
        return "at no gain of the sweep"
    if how == "at or below":
        return f"already at the smallest gain of the sweep ({gain:g} kg/(s V))"
    return f"at about {gain:.3g} kg/(s V) (log-linear between grid points)"


def _json_ready(value: object) -> object:
    """NaN becomes null, recursively."""
    if isinstance(value, dict):
        return {key: _json_ready(item) for key, item in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run(arguments: argparse.Namespace) -> int:
    """Sweep, print and write; returns the exit code."""
    from pneusus_hil.bound.run import warm_start_candidates
    from pneusus_hil.bound.sizing import (
        gain_for_change,
        run_sizing,
        sizing_table,
        write_sizing_plot,
    )
    from pneusus_hil.cli.bound import controller_list
    from pneusus_hil.sim.comparison import print_stderr
    from pneusus_hil.sim.scenario import resolve_scenario

    started = time.perf_counter()
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    settings = bound_settings(arguments)
    gains = _numbers("--valve-flow-gain", arguments.valve_flow_gain, 0.0, 1.0)
    scenario = resolve_scenario(arguments.scenario)
    limits = (_numbers("--valve-voltage-limit", arguments.valve_voltage_limit, 0.0, 100.0)
              if arguments.valve_voltage_limit else [scenario.controller.saturation_bound_v])
    chosen = controller_list(arguments.controllers)
    controllers = [name for name in (chosen or warm_start_candidates()) if name != "passive"]
    out_dir = Path(arguments.out or f"out/sizing-{scenario.name}-{rate_hz:g}hz")
    out_dir.mkdir(parents=True, exist_ok=True)
    points = run_sizing(scenario, rate_hz, gains, limits, controllers, settings, duration_s,
                        report=print_stderr)
    table = sizing_table(points, controllers)
    answers = []
    for limit in limits:
        phrases = [_gain_phrase(*gain_for_change(points, limit, TARGET_CHANGE, which))
                   for which in ("best", "bound")]
        answers.append(f"u_B {limit:g} V: -50 % against passive is reached by the best "
                       f"controller {phrases[0]}, by the bound {phrases[1]}")
    failures = [f"valve {p.flow_gain_kg_s_v:g} kg/(s V), u_B {p.voltage_limit_v:g} V: "
                f"{p.bound_note}" for p in points if not math.isfinite(p.bound_wk_m_s2)]
    title = f"Valve sizing, scenario {scenario.name}, {rate_hz:g} Hz"
    plot = write_sizing_plot(points, controllers, out_dir / "sizing.png", title)
    markdown = (f"# {title}\n\nISO 2631-1 Wk RMS in m/s^2 (change against passive). The bound is "
                "the best ride found with full preview (a local optimum, not a proof).\n\n"
                f"{table}\n\n" + "\n".join(f"- {line}" for line in answers + failures) + "\n")
    (out_dir / "sizing.md").write_text(markdown)
    (out_dir / "sizing.json").write_text(json.dumps(
        [_json_ready({**p.__dict__, "best_controller": p.best_controller()[0]})
         for p in points], indent=2, allow_nan=False) + "\n")
    print(f"{title}\n")
    print(table)
    print()
    for line in answers + failures:
        print(line)
    print(f"wrote sizing.md, sizing.json, {plot.name} to {out_dir}/")
    print(f"wall time {time.perf_counter() - started:.1f} s")
    return 0
