"""``pneusus-hil suite``: every road of a suite x every controller x every rate.

Writes ``suite.json``, ``suite.csv`` (one row per road x controller x rate), ``summary.md`` and
one heat map ``heatmap-<rate>hz.png`` per rate to ``--out``; progress (runs done/total, ETA)
goes to stderr, the summary and the wall time to stdout. ``--bound`` adds the comfort bound of
every road and rate (rows of controller ``bound``) and every row's share of the achievable
improvement; ``--heatmap share`` colours the heat map by that share. ``--sensor-path`` runs every
controller but passive a second time through the daemon's measurement and command paths
(wire quantisation, the model-based estimator, the nominal mass, the safety gate): its rows
say ``measurement_path = "sensor_path"`` and are the ``<controller> (sensor)`` columns of the
summary and the heat maps, and the summary compares them with full state.

Before the first run every job's length is checked (at least a few control periods), the
memory of the largest job times the parallel workers (:mod:`pneusus_hil.sim.memory`) and
``--out`` (created, a probe file written). The files are written all or none through a
staging directory: a failure (a full disk) is one line, exit code 2, and leaves none of them.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING

from pneusus_hil.cli.bound import add_bound_options, bound_settings
from pneusus_hil.cli.options import (
    check_output_directory,
    choices_epilog,
    controllers_section,
    parse_rate_hz,
)
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import final_paths, staged_directory, writing_outputs
from pneusus_hil.sim.closed_loop import check_duration
from pneusus_hil.sim.comparison import print_stderr
from pneusus_hil.sim.hil_reference import ESTIMATED_COLUMNS
from pneusus_hil.sim.memory import (
    MemoryEstimate,
    check_memory,
    count_signal_columns,
    estimate_memory,
    run_rows,
)
from pneusus_hil.sim.scenario import Scenario

if TYPE_CHECKING:
    from pneusus_hil.suite.runner import SuiteJob

#: Every registered controller except the one that is known to diverge.
DEFAULT_CONTROLLERS: tuple[str, ...] = tuple(
    name for name in CONTROLLER_NAMES if name != "proposed_paper_literal"
)
DEFAULT_RATE_HZ = 500.0
MAXIMUM_WORKERS = 64


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``suite`` parser."""
    parser = subparsers.add_parser(
        "suite",
        help="run the road suite (roads x controllers x rates) and write a report",
        description="Run every road of the built-in suite (or of --suite FILE.toml) with every "
        "controller at every rate, in simulated time; write suite.json, suite.csv, summary.md "
        "and a heat map per rate to --out.",
        epilog=choices_epilog(controllers_section()),
    )
    parser.add_argument(
        "--controllers",
        default=None,
        help="comma-separated controllers, see the list below; passive always runs as the "
        "reference (default: the suite file's, else every registered controller but "
        "proposed_paper_literal)",
    )
    parser.add_argument(
        "--rate-hz",
        nargs="+",
        default=None,
        help="one or more control rates in Hz, space or comma separated (default: the suite "
        f"file's, else {DEFAULT_RATE_HZ:g})",
    )
    parser.add_argument("--out", default=None, help="output directory (default: out/suite-NAME)")
    parser.add_argument(
        "--quick", action="store_true", help="a small subset: one short road of every kind"
    )
    parser.add_argument("--suite", default=None,
                        help="a suite TOML file, e.g. scenarios/suite-example.toml (default: the "
                        "built-in suite)")
    parser.add_argument(
        "--jobs", default="1", help="worker processes; the runs are independent (default: 1)"
    )
    parser.add_argument(
        "--bound", action="store_true",
        help="also compute the comfort bound of every road and rate (an optimal control "
        "problem per road) and the share of the achievable improvement per controller",
    )
    parser.add_argument(
        "--heatmap", default="change", choices=("change", "share"),
        help="heat-map colour: change (Wk change against passive) or share (with --bound, the "
        "share of the achievable improvement) (default: change)",
    )
    parser.add_argument(
        "--sensor-path", action="store_true",
        help="also run every controller but passive through the daemon's measurement path "
        "(quantised heights and pressure, the model-based estimator, the nominal mass) and "
        "report it next to the full-state run",
    )
    add_bound_options(parser)
    parser.set_defaults(func=run, weighting="iso_wk")


def _controllers(text: str | None, default: tuple[str, ...] | None) -> list[str]:
    if text is None:
        return list(default or DEFAULT_CONTROLLERS)
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ConfigError("--controllers", text, "name at least one controller")
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ConfigError("--controllers", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    return names


def _rates(texts: list[str] | None, default: tuple[float, ...] | None) -> list[float]:
    if texts is None:
        return list(default or (DEFAULT_RATE_HZ,))
    parts = [part for text in texts for part in text.split(",") if part.strip()]
    if not parts:
        raise ConfigError("--rate-hz", " ".join(texts), "name at least one rate")
    return list(dict.fromkeys(parse_rate_hz(part.strip()) for part in parts))


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ConfigError("--jobs", text, "must be an integer") from None
    if not 1 <= value <= MAXIMUM_WORKERS:
        raise ConfigError("--jobs", text, f"allowed: 1 to {MAXIMUM_WORKERS}")
    return value


def run(arguments: argparse.Namespace) -> int:
    """Plan, run and report the suite; returns the exit code."""
    from pneusus_hil.suite.definition import builtin_suite, load_suite, quick_suite
    from pneusus_hil.suite.report import markdown_summary, write_csv, write_heatmap, write_json
    from pneusus_hil.suite.runner import format_progress, plan_jobs, run_jobs, suite_rows

    started = time.perf_counter()
    if arguments.heatmap == "share" and not arguments.bound:
        raise ConfigError("--heatmap", "share", "needs --bound (the share is against the bound)")
    settings = bound_settings(arguments) if arguments.bound else None
    if arguments.suite is not None and arguments.quick:
        raise ConfigError("--quick", True, "not with --suite (a suite file says its own roads)")
    if arguments.suite is not None:
        definition = load_suite(arguments.suite)
    else:
        definition = quick_suite() if arguments.quick else builtin_suite()
    controllers = _controllers(arguments.controllers, definition.controllers)
    rates = _rates(arguments.rate_hz, definition.rates_hz)
    workers = _workers(arguments.jobs)
    jobs = plan_jobs(definition, controllers, rates, sensor_path=arguments.sensor_path)
    _check_jobs(jobs, workers)
    out_dir = check_output_directory("--out", arguments.out or f"out/suite-{definition.name}")
    names = {job.controller for job in jobs}
    paths = " (full state and sensor path)" if arguments.sensor_path else ""
    print_stderr(
        f"suite {definition.name}: {len(definition.cases)} roads x {len(names)} controllers"
        f"{paths} x {len(rates)} rate(s) = {len(jobs)} runs, {workers} worker(s)"
    )

    def progress(done: int, total: int, result) -> None:
        print_stderr(format_progress(done, total, time.perf_counter() - started, result))

    results = run_jobs(jobs, workers, progress)
    rows = suite_rows(results)
    if settings is not None:
        from pneusus_hil.suite.bound_jobs import (
            BoundJob,
            add_bound_rows,
            format_bound_progress,
            run_bound_jobs,
        )

        bound_jobs = [BoundJob(case, float(rate), settings)
                      for rate in rates for case in definition.cases]
        print_stderr(f"comfort bound: {len(bound_jobs)} optimal control problems")

        def bound_progress(done: int, total: int, result) -> None:
            print_stderr(format_bound_progress(done, total, result))

        rows = add_bound_rows(rows, run_bound_jobs(bound_jobs, workers, bound_progress))
    wall_time_s = time.perf_counter() - started
    metadata = {
        "suite": definition.name,
        "roads": [case.name for case in definition.cases],
        "controllers": _ordered_controllers(rows),
        "rates_hz": rates,
        "runs": len(rows),
        "sensor_path": bool(arguments.sensor_path),
        "workers": workers,
        "wall_time_s": wall_time_s,
        "bound": settings is not None,
    }
    title = f"Road suite `{definition.name}`"
    summary = markdown_summary(rows, title, wall_time_s)
    print(summary, flush=True)
    with writing_outputs("--out", out_dir), staged_directory(out_dir) as staging:
        written = [
            write_json(rows, staging / "suite.json", metadata),
            write_csv(rows, staging / "suite.csv"),
        ]
        summary_path = staging / "summary.md"
        summary_path.write_text(summary)
        written.append(summary_path)
        for rate in rates:
            written.append(write_heatmap(rows, rate, staging / f"heatmap-{rate:g}hz.png",
                                         title.replace("`", ""), arguments.heatmap))
    written = final_paths(written, staging, out_dir)
    print(f"wrote {len(written)} files to {out_dir}/: " + ", ".join(p.name for p in written))
    print(f"wall time {time.perf_counter() - started:.1f} s")
    return 0


def _check_jobs(jobs: list[SuiteJob], workers: int) -> None:
    """Every job covers a few control periods; the largest job, once per parallel worker, fits
    in memory. One line naming the road otherwise, before any job runs."""
    largest: tuple[int, int] = (0, 0)
    signals: dict[tuple[str, float, bool], int] = {}
    scenarios: dict[str, Scenario] = {}
    for job in jobs:
        scenario = scenarios.get(job.case.name)
        if scenario is None:
            scenario = scenarios[job.case.name] = job.case.scenario()
        check_duration(scenario.duration_s, job.rate_hz, f"case {job.case.name!r}: duration_s",
                       "--rate-hz")
        key = (job.controller, job.rate_hz, job.sensor_path)
        if key not in signals:
            controller = make_controller(job.controller, scenario.controller, job.rate_hz)
            signals[key] = count_signal_columns(controller)
            if job.sensor_path:  # the estimated velocities are recorded too
                signals[key] += len(ESTIMATED_COLUMNS)
        largest = max(largest, (run_rows(scenario.duration_s, job.rate_hz), signals[key]))
    if not jobs:
        return
    together = min(workers, len(jobs))
    one = estimate_memory(largest[0], [largest[1]])
    check_memory(MemoryEstimate(one.rows, one.columns * together, together),
                 f"the suite's largest run on {together} worker(s)")


def _ordered_controllers(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(row["controller"] for row in rows))
