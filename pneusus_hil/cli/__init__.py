"""Command line of pneusus-hil: one module per subcommand, registered here by name.

Each subcommand module defines ``register(subparsers)`` which adds its parser and sets
``func`` to a callable taking the parsed namespace and returning the exit code. User errors
(:class:`~pneusus_hil.errors.PneususError`) are printed as one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pneusus_hil.cli.options import HelpFormatter, add_version_option
from pneusus_hil.errors import PneususError

SUBCOMMAND_MODULES: tuple[str, ...] = (
    "simulate",
    "compare",
    "dbc_report",
    "run",
    "demo",
    "replay",
    "report",
    "suite",
    "sweep",
    "examples",
    "bound",
    "sizing",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="pneusus-hil",
        description="Pneumatic active suspension: offline simulation and comparison of the "
        "controllers, the CAN-bus controller daemon, the HIL demo, replay of recorded bus logs, "
        "reports, road suites, sweeps and the comfort bound. `pneusus-hil COMMAND --help` "
        "describes each command, its choices and its defaults; the plant emulator is the "
        "separate command pneusus-emulator.",
        formatter_class=HelpFormatter,
    )
    add_version_option(parser)
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        module = importlib.import_module(f"pneusus_hil.cli.{name}")
        module.register(subparsers)
    for subparser in subparsers.choices.values():
        subparser.formatter_class = HelpFormatter
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pneusus-hil``; returns the process exit code."""
    parser = build_parser()
    arguments = parser.parse_args(argv)
    try:
        return int(arguments.func(arguments) or 0)
    except PneususError as error:
        print(f"pneusus-hil: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pneusus-hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``pneusus-hil dbc-report | head``): not an error of ours.
        sys.stderr.close()
        return 0

