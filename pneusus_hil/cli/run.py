"""``pneusus-hil run --config FILE``: the controller daemon.

Before the daemon starts, every file it will write is checked (:func:`check_written_paths`):
the candump log (``[log] candump``), the telemetry recording (``[telemetry] path`` with
``sink = "file"``) and the freshness file (``[security] freshness_path``, with a key) must not be
directories, and their directories are created and proven writable; a path that cannot be
created is one line naming the file and the field, exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from pneusus_hil.cli.options import (
    add_timing_option,
    choices_epilog,
    controllers_section,
    parse_timing,
    timing_section,
)
from pneusus_hil.daemon.config import DaemonConfig, load_daemon_config
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import check_output_file


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` parser."""
    parser = subparsers.add_parser(
        "run", help="run the controller daemon on a CAN bus",
        description="Run the controller daemon: each sensor frame on the bus drives one control "
        "period (receive checks, estimator, state machine, controller, safety gate) and is "
        "answered with a valve command; status frames follow their schedule. The bus, the "
        "controller ([daemon] controller, one of the list below), the candump log, telemetry "
        "and security come from --config (deploy/config/ecu.toml is an example, its format is "
        "documented in pneusus_hil/daemon/config.py). Stops on SIGTERM or Ctrl-C with a last "
        "0 V command; exit 2 for a bad configuration.",
        epilog=choices_epilog(timing_section(), controllers_section()),
    )
    parser.add_argument("--config", required=True, help="daemon configuration TOML file")
    parser.add_argument(
        "--duration-s",
        default=None,
        help="stop after this many seconds (default: run until stopped)",
    )
    add_timing_option(parser, "realtime", deprecated={"--lockstep": "lockstep"})
    parser.add_argument(
        "--recording-id",
        default=None,
        help="telemetry: Rerun recording id to share with the emulator (default: a new one)",
    )
    parser.add_argument(
        "--no-telemetry-blueprint",
        action="store_true",
        help="telemetry: do not send the viewer layout (another process of the recording does)",
    )
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Load and validate the configuration, then run the daemon until stopped."""
    from pneusus_hil.daemon.service import run_daemon

    lockstep = parse_timing(arguments.timing) == "lockstep"
    config = load_daemon_config(arguments.config)
    config.check_paths()
    check_written_paths(config)
    duration_s = None
    if arguments.duration_s is not None:
        try:
            duration_s = float(arguments.duration_s)
        except ValueError:
            raise ConfigError("--duration-s", arguments.duration_s, "must be a number") from None
        if not duration_s > 0.0:
            raise ConfigError("--duration-s", arguments.duration_s, "must be > 0")
    recording_id = None
    if arguments.recording_id is not None:
        from pneusus_hil.telemetry.stream import checked_recording_id

        recording_id = checked_recording_id("--recording-id", arguments.recording_id)
    summary = run_daemon(config, duration_s=duration_s, lockstep=lockstep,
                         recording_id=recording_id,
                         send_blueprint=not arguments.no_telemetry_blueprint)
    if summary.failure:
        print(f"pneusus-hil: error: {summary.failure}", file=sys.stderr, flush=True)
    reconnects = f", {summary.reconnects} reconnections" if summary.reconnects else ""
    # In lock-step nothing waits for the wall clock, so a long step is no missed deadline.
    overruns = "" if lockstep else f"{summary.overruns} overruns (handling > one period), "
    print(
        f"daemon stopped: {summary.control_steps} control steps, {summary.engagements} "
        f"engagements, {overruns}{summary.bus_errors} bus errors{reconnects}", flush=True
    )
    if summary.held_periods:
        print(f"degraded operation: {summary.held_periods} periods held, "
              f"{summary.bridged_periods} periods bridged by the road model", flush=True)
    if summary.safe_episodes:
        causes = ", ".join(f"{count} {cause}" for cause, count in summary.safe_episodes.items())
        print(f"SAFE episodes: {sum(summary.safe_episodes.values())} ({causes})", flush=True)
    if summary.frame_rate_warning:
        print(f"warning: {summary.frame_rate_warning}", flush=True)
    if summary.static_pressure_warning:
        print(f"warning: {summary.static_pressure_warning}", flush=True)
    estimation = summary.estimation
    if estimation.any() or summary.computation_failures:
        print(f"estimation: {estimation.rejected_body_samples} body and "
              f"{estimation.rejected_wheel_samples} wheel height samples rejected, "
              f"{estimation.implausible_restarts} implausible-estimate restarts, "
              f"{estimation.numeric_restarts} numeric restarts, "
              f"{summary.computation_failures} failed control periods", flush=True)
    handling = summary.handling_times_s
    if handling.count:
        what = "step time" if lockstep else "loop timing: handling"
        why = (" (lock-step: the wall time each period took; nothing waits for the clock, so "
               "there are no overruns)") if lockstep else ""
        print(f"{what} p50 {1e6 * handling.quantile_s(0.5):.0f} us, p99 "
              f"{1e6 * handling.quantile_s(0.99):.0f} us, max {1e6 * handling.maximum_s:.0f} us "
              f"over {handling.count} periods{why}")
    if summary.telemetry:
        print(summary.telemetry, flush=True)
    return summary.exit_code


def check_written_paths(config: DaemonConfig) -> None:
    """Raise a one-line ConfigError (file, field, path, why) when a file the daemon writes
    cannot be created; creates the directories it needs."""
    written = {
        "log.candump": config.log.candump_path,
        "telemetry.path": config.telemetry.path if config.telemetry.kind == "file" else None,
        "security.freshness_path": (config.security.freshness_path
                                    if config.security.key_path is not None else None),
    }
    for field, path in written.items():
        if path is not None:
            check_output_file(field, path, config.source)
