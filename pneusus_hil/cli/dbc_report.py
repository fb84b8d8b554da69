"""``pneusus-hil dbc-report``: bus budget of the CAN matrix (worst-case bits, rates, load)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pneusus_hil.can.bus_budget import DEFAULT_CONTROL_RATE_HZ, format_report
from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec
from pneusus_hil.config import number

MAX_RATE_HZ = 10_000.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``dbc-report`` subcommand."""
    parser = subparsers.add_parser(
        "dbc-report",
        help="bus budget of the DBC: worst-case bits, rate and share per frame, total load",
        description=(
            "Per frame: worst-case bits with bit stuffing, rate and share of the bus; the total "
            "load at 500 kbit/s and 1 Mbit/s, and the highest control rate each bitrate allows "
            "under 50 % load."
        ),
    )
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH,
                        help="DBC file (default: the project's dbc/pneusus.dbc)")
    parser.add_argument("--rate-hz", type=float, default=DEFAULT_CONTROL_RATE_HZ,
                        help="control rate in Hz for the control-rate frames "
                        "(default: %(default)g)")
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Print the report; returns the exit code."""
    rate_hz = number(arguments.rate_hz, "--rate-hz", low=0.0, high=MAX_RATE_HZ,
                     low_inclusive=False)
    codec = Codec.from_dbc(arguments.dbc)
    print(format_report(codec.specs, rate_hz, source=_display_path(arguments.dbc)))
    return 0


def _display_path(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)
