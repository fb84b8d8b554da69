"""Options shared by the subcommands, validated into one-line ConfigErrors.

:func:`check_output_directory` is the one check of every ``--out`` (simulate, compare, suite,
report, examples, demo and ``pneusus-emulator``): call it before any work is done.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pneusus_hil import files
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import MAXIMUM_RATE_HZ, MINIMUM_RATE_HZ, check_duration
from pneusus_hil.sim.scenario import Scenario

MAXIMUM_DURATION_S = 3600.0
"""Longest simulated time of an offline run or an emulator run, in s."""


def add_simulation_options(parser: argparse.ArgumentParser) -> None:
    """--scenario, --rate-hz, --duration-s, --out."""
    parser.add_argument(
        "--scenario",
        default="paper",
        help="built-in scenario (paper, iso8608-c, bump) or a scenario TOML file (default: paper)",
    )
    parser.add_argument("--rate-hz", default="1000", help="control rate in Hz (default: 1000)")
    parser.add_argument(
        "--duration-s", default=None, help="simulated time in s (default: the scenario's)"
    )
    parser.add_argument("--out", default=None, help="output directory")


def check_output_directory(option: str, path: str | Path) -> Path:
    """The output directory of ``option`` (``--out``), created and proven writable before any
    work is done; one-line ConfigError naming the option, the path and why not (a file, under
    a file, under /proc or /sys, cannot be created, not writable, full disk).

    See :func:`pneusus_hil.files.check_output_directory`; write the outputs into it with
    :func:`pneusus_hil.files.staged_directory` (or :func:`~pneusus_hil.files.atomic_file`)
    inside :func:`pneusus_hil.files.writing_outputs` so a failure is one line too.
    """
    return files.check_output_directory(option, path)


def parse_rate_hz(text: str) -> float:
    """The control rate; must be a finite number in [50, 20000] Hz."""
    rate = _parse_float("--rate-hz", text)
    if not MINIMUM_RATE_HZ <= rate <= MAXIMUM_RATE_HZ:
        raise ConfigError(
            "--rate-hz", text, f"allowed: {MINIMUM_RATE_HZ:g} to {MAXIMUM_RATE_HZ:g} Hz"
        )
    return rate


def parse_duration_s(text: str | None) -> float | None:
    """The simulated duration; None keeps the scenario's."""
    if text is None:
        return None
    duration = _parse_float("--duration-s", text)
    if not 0.0 < duration <= MAXIMUM_DURATION_S:
        raise ConfigError("--duration-s", text, f"allowed: > 0 and <= {MAXIMUM_DURATION_S:g} s")
    return duration


def check_run_length(duration_s: float | None, scenario: Scenario, rate_hz: float) -> float:
    """The run's duration (``--duration-s``, else the scenario's ``duration_s``) in s, checked
    to cover at least a few control periods of ``--rate-hz``; returns it."""
    if duration_s is not None:
        check_duration(duration_s, rate_hz, "--duration-s", "--rate-hz")
        return duration_s
    check_duration(scenario.duration_s, rate_hz, f"duration_s of scenario {scenario.name}",
                   "--rate-hz")
    return scenario.duration_s


def _parse_float(option: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(option, text, "must be a number") from None
    if not math.isfinite(value):
        raise ConfigError(option, text, "must be finite")
    return value
