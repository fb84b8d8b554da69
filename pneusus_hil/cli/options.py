"""Options shared by the subcommands, validated into one-line ConfigErrors, and their help.

:func:`check_output_directory` is the one check of every ``--out`` (simulate, compare, suite,
report, examples, demo and ``pneusus-emulator``): call it before any work is done.

One vocabulary for every command: ``--timing lockstep|realtime`` (:func:`add_timing_option`;
the old ``demo --realtime``, ``run --lockstep`` and ``pneusus-emulator --mode`` still work,
hidden from the help, and say that they are deprecated when used), ``--version``
(:func:`add_version_option`), and a help that lists every accepted choice with a sentence
(:func:`choices_epilog`) and shows every default (:class:`HelpFormatter`).
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
from collections.abc import Iterable, Sequence
from importlib import metadata
from pathlib import Path

from pneusus_hil import files
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import MAXIMUM_RATE_HZ, MINIMUM_RATE_HZ, check_duration
from pneusus_hil.sim.scenario import Scenario

MAXIMUM_DURATION_S = 3600.0
"""Longest simulated time of an offline run or an emulator run, in s."""

TIMING_MODES: tuple[str, ...] = ("lockstep", "realtime")
"""The two ways a HIL run keeps time (``--timing``)."""
TIMING_DESCRIPTIONS: dict[str, str] = {
    "lockstep": "the emulator advances one plant period per answered sensor frame and the "
    "daemon runs on frame time: deterministic, as fast as the processes go (CI, demo, replay "
    "bit for bit)",
    "realtime": "the emulator paces its periods by the wall clock and the daemon runs on its "
    "monotonic clock, as on the ECU (late frames, timeouts and overruns are real)",
}
FIGURE_FORMATS: tuple[str, ...] = ("png", "svg", "pdf")
"""File formats of the figures (``--format``)."""
FIGURE_FORMAT_DESCRIPTIONS: dict[str, str] = {
    "png": "raster, 200 dpi (the README's)",
    "svg": "vector, for the web and for editing",
    "pdf": "vector, for print (fonts embedded)",
}
_HELP_WIDTH = 100


def package_version() -> str:
    """The installed pneusus-hil version (``0.1.0``), or ``unknown`` outside an install."""
    try:
        return metadata.version("pneusus-hil")
    except metadata.PackageNotFoundError:
        return "unknown"


def add_version_option(parser: argparse.ArgumentParser) -> None:
    """``--version``: print ``PROG VERSION`` and exit 0."""
    parser.add_argument("--version", action="version",
                        version=f"{parser.prog} {package_version()}",
                        help="print the version and exit")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions wrapped paragraph by paragraph, lists (lines indented by two spaces) kept as
    written, and every option's default shown: an option whose help does not say
    ``(default: ...)`` itself gets ``(default: VALUE)`` appended (flags, required options and
    positional arguments excepted)."""

    def __init__(self, prog: str, **keywords: object) -> None:
        keywords.setdefault("width", _HELP_WIDTH)
        keywords.setdefault("max_help_position", 32)
        super().__init__(prog, **keywords)  # type: ignore[arg-type]

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = []
        for paragraph in textwrap.dedent(text).strip("\n").split("\n\n"):
            lines = paragraph.splitlines()
            if any(line.startswith("  ") for line in lines[1:]) or paragraph.startswith("  "):
                paragraphs.append("\n".join(indent + line for line in lines))
            else:
                paragraphs.append(textwrap.fill(" ".join(paragraph.split()), width,
                                                initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(paragraphs)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if ("(default" in text or not action.option_strings or action.required
                or action.default in (None, False, True, argparse.SUPPRESS)
                or isinstance(action, argparse._VersionAction)):
            return text
        return f"{text} (default: %(default)s)"


def choices_section(title: str, descriptions: dict[str, str]) -> str:
    """``title:`` and one indented line per choice with its description (wrapped)."""
    width = max(len(name) for name in descriptions) + 2
    lines = [f"{title}:"]
    for name, description in descriptions.items():
        wrapped = textwrap.wrap(description, _HELP_WIDTH - width - 4) or [""]
        lines.append(f"  {name:<{width}}{wrapped[0]}")
        lines += [f"  {'':<{width}}{line}" for line in wrapped[1:]]
    return "\n".join(lines)


def controller_descriptions(names: Iterable[str] | None = None) -> dict[str, str]:
    """One sentence per registered controller (the registry's), in registry order."""
    from pneusus_hil.control.registry import CONTROLLER_DESCRIPTIONS

    wanted = set(CONTROLLER_DESCRIPTIONS if names is None else names)
    return {name: text for name, text in CONTROLLER_DESCRIPTIONS.items() if name in wanted}


_SCENARIO_NOTES = {
    "iso8608-c": "ISO 8608 class C random road at 20 m/s (seed 1), x1(0) = 0, constant 550 kg, "
    "10 s.",
}
"""Where a builder's docstring speaks of its parameters rather than of the built-in."""


def scenario_descriptions() -> dict[str, str]:
    """The built-in scenarios with the first line of their builder's docstring."""
    from pneusus_hil.sim.scenario import BUILTIN_SCENARIOS

    return {name: _SCENARIO_NOTES.get(name) or (builder.__doc__ or name).strip().splitlines()[0]
            for name, builder in BUILTIN_SCENARIOS.items()}


def choices_epilog(*sections: str) -> str:
    """The epilog of a subcommand's help: its choice lists, one blank line apart."""
    return "\n\n".join(sections)


def controllers_section(names: Iterable[str] | None = None) -> str:
    """The ``controllers:`` list of a help text."""
    return choices_section("controllers", controller_descriptions(names))


def scenarios_section() -> str:
    """The ``built-in scenarios:`` list (a scenario TOML file is accepted too)."""
    return choices_section("built-in scenarios (or a scenario TOML file, see "
                           "scenarios/example.toml)", scenario_descriptions())


def timing_section() -> str:
    """The ``timing:`` list."""
    return choices_section("timing (--timing)", TIMING_DESCRIPTIONS)


def sinks_section() -> str:
    """The ``telemetry sinks:`` list."""
    from pneusus_hil.telemetry.sink import SINK_DESCRIPTIONS

    return choices_section("telemetry sinks (--telemetry)", SINK_DESCRIPTIONS)


def formats_section() -> str:
    """The ``figure formats:`` list."""
    return choices_section("figure formats (--format)", FIGURE_FORMAT_DESCRIPTIONS)


def parse_choice(option: str, text: str, allowed: Sequence[str]) -> str:
    """``text`` if it is one of ``allowed``, else a one-line ConfigError naming ``option``."""
    if text not in allowed:
        raise ConfigError(option, text, f"allowed: {', '.join(allowed)}")
    return text


def parse_timing(text: str) -> str:
    """``lockstep`` or ``realtime`` (``--timing``)."""
    return parse_choice("--timing", text, TIMING_MODES)


def parse_format(text: str) -> str:
    """``png``, ``svg`` or ``pdf`` (``--format``)."""
    return parse_choice("--format", text, FIGURE_FORMATS)


def add_format_option(parser: argparse.ArgumentParser) -> None:
    """``--format png|svg|pdf`` of the figures."""
    parser.add_argument("--format", default="png",
                        help=f"file format of the figures: {', '.join(FIGURE_FORMATS)} "
                        "(default: png)")


class _DeprecatedTiming(argparse.Action):
    """An old spelling of ``--timing``: sets it, hidden from the help, and says so on stderr."""

    def __init__(self, option_strings: Sequence[str], dest: str, timing: str | None = None,
                 **keywords: object) -> None:
        self.timing = timing
        keywords.pop("nargs", None)
        super().__init__(option_strings, dest, nargs=0 if timing else None,
                         default=argparse.SUPPRESS, help=argparse.SUPPRESS,
                         **keywords)  # type: ignore[arg-type]

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        timing = self.timing or str(values)
        if timing not in TIMING_MODES:
            parser.error(f"argument {option_string}: {timing!r}: allowed: "
                         f"{', '.join(TIMING_MODES)} (deprecated: use --timing)")
        print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed; "
              f"use --timing {timing}", file=sys.stderr)
        namespace.timing = timing


def add_timing_option(parser: argparse.ArgumentParser, default: str,
                      deprecated: dict[str, str | None] | None = None) -> None:
    """``--timing lockstep|realtime`` with ``default``; ``deprecated`` maps old spellings to
    the mode they set (``None``: the old option takes the mode as its value, like ``--mode``)."""
    parser.add_argument(
        "--timing", default=default, metavar="{lockstep,realtime}",
        help=f"lockstep (frame time, deterministic) or realtime (wall clock) (default: "
        f"{default})")
    for option, timing in (deprecated or {}).items():
        parser.add_argument(option, dest="timing", action=_DeprecatedTiming, timing=timing)


SCENARIO_HELP = ("built-in scenario (paper, iso8608-c, bump: see below) or a scenario TOML "
                 "file (default: paper)")


def add_simulation_options(parser: argparse.ArgumentParser, out_default: str) -> None:
    """--scenario, --rate-hz, --duration-s, --out (``out_default`` says what it is)."""
    parser.add_argument("--scenario", default="paper", help=SCENARIO_HELP)
    parser.add_argument("--rate-hz", default="1000", help="control rate in Hz (default: 1000)")
    parser.add_argument(
        "--duration-s", default=None, help="simulated time in s (default: the scenario's)"
    )
    parser.add_argument("--out", default=None,
                        help=f"output directory (default: {out_default})")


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
