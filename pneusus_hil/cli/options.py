"""Options shared by the simulation subcommands, validated into one-line ConfigErrors."""

from __future__ import annotations

import argparse
import math

from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import MAXIMUM_RATE_HZ, MINIMUM_RATE_HZ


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
    if not 0.0 < duration <= 3600.0:
        raise ConfigError("--duration-s", text, "allowed: > 0 and <= 3600 s")
    return duration


def _parse_float(option: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(option, text, "must be a number") from None
    if not math.isfinite(value):
        raise ConfigError(option, text, "must be finite")
    return value
