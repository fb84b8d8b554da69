"""``pneusus-hil replay LOG``: a recorded bus log through a fresh controller, commands diffed.

Exit code 0 when every replayed command is within ``--tolerance-v`` of the recorded one,
1 when they diverge (the report names the first divergence), 2 for bad input.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pneusus_hil.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` parser."""
    parser = subparsers.add_parser(
        "replay",
        help="replay a recorded candump .log / .blf through the controller and diff commands",
        description="Feed a recorded bus log in order through a fresh daemon core (decoder, "
        "receive monitor, estimator, controller) on the log's timestamps and compare its "
        "valve commands with the recorded ones.",
    )
    parser.add_argument("log", help="candump .log or .blf file recorded by the daemon")
    parser.add_argument(
        "--config",
        default=None,
        help="the daemon configuration of the recorded run (default: daemon.toml beside the "
        "log if there is one, else the built-in defaults)",
    )
    parser.add_argument(
        "--tolerance-v", default="0.001", help="largest accepted |difference| in V (default: 0.001)"
    )
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Replay and print the report; 0 within tolerance, 1 diverged."""
    from pneusus_hil.daemon.config import DaemonConfig, load_daemon_config
    from pneusus_hil.replay import replay_log

    try:
        tolerance_v = float(arguments.tolerance_v)
    except ValueError:
        raise ConfigError("--tolerance-v", arguments.tolerance_v, "must be a number") from None
    if not (math.isfinite(tolerance_v) and tolerance_v >= 0.0):
        raise ConfigError("--tolerance-v", arguments.tolerance_v, "must be finite and >= 0 V")
    log_path = Path(arguments.log)
    config_path = Path(arguments.config) if arguments.config else log_path.parent / "daemon.toml"
    if arguments.config or config_path.is_file():
        config = load_daemon_config(config_path)
        origin = str(config_path)
    else:
        config = DaemonConfig()
        origin = "built-in defaults (no daemon.toml beside the log)"
    result = replay_log(log_path, config, tolerance_v)
    result.notes.insert(0, f"configuration: {origin}")
    print("\n".join(result.report_lines()))
    return 0 if result.within_tolerance else 1
