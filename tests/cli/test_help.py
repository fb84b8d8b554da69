"""One command-line vocabulary: every help lists its choices and defaults, one timing flag.

The help of every ``pneusus-hil`` subcommand and of ``pneusus-emulator`` is read as a user reads
it (``COMMAND --help``) and checked against the registries it must agree with: the controllers,
the built-in scenarios, the telemetry sinks, the timing modes, the transports and every
``choices=`` of argparse. The three old timing spellings (``demo --realtime``, ``run
--lockstep``, ``pneusus-emulator --mode``) must be the one ``--timing`` option.
"""

from __future__ import annotations

import argparse
import re

import pytest

from pneusus_hil.can.transport import INTERFACES
from pneusus_hil.cli import build_parser, main
from pneusus_hil.cli import emulator as emulator_cli
from pneusus_hil.cli.options import FIGURE_FORMATS, TIMING_MODES, package_version
from pneusus_hil.control.registry import CONTROLLER_DESCRIPTIONS, CONTROLLER_NAMES
from pneusus_hil.sim.scenario import BUILTIN_SCENARIOS
from pneusus_hil.telemetry.sink import SINKS

#: Values an option accepts that argparse does not know (validated after parsing).
ACCEPTED: dict[str, tuple[str, ...]] = {
    "--controller": CONTROLLER_NAMES,
    "--controllers": CONTROLLER_NAMES,
    "--scenario": tuple(BUILTIN_SCENARIOS),
    "--telemetry": SINKS,
    "--timing": TIMING_MODES,
    "--interface": INTERFACES,
    "--format": FIGURE_FORMATS,
}
DEPRECATED_TIMING = {"run": "--lockstep", "demo": "--realtime", "pneusus-emulator": "--mode"}


def _parsers() -> dict[str, argparse.ArgumentParser]:
    top = build_parser()
    subparsers = next(action for action in top._actions
                      if isinstance(action, argparse._SubParsersAction))
    parsers = dict(subparsers.choices)
    parsers["pneusus-emulator"] = emulator_cli.build_parser()
    return parsers


PARSERS = _parsers()


def _flat(text: str) -> str:
    return " ".join(text.split())


def _shown_options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [action for action in parser._actions
            if action.option_strings and action.help is not argparse.SUPPRESS
            and not isinstance(action, argparse._HelpAction | argparse._VersionAction)]


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_command_has_a_description_paragraph(name: str) -> None:
    description = PARSERS[name].description or ""
    assert len(description.split()) >= 20, f"{name}: {description!r}"


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_option_shows_its_default(name: str) -> None:
    parser = PARSERS[name]
    formatter = parser._get_formatter()
    for action in _shown_options(parser):
        if action.required or action.nargs == 0:  # required options and flags have none
            continue
        shown = _flat(formatter._get_help_string(action) or "")
        assert "(default: " in shown, f"{name} {action.option_strings[0]}: {shown!r}"
        if isinstance(action.default, str) and action.default and "/" not in action.default:
            assert action.default in shown or "%(default)" in shown, (
                f"{name} {action.option_strings[0]}: default {action.default!r} not in {shown!r}")


@pytest.mark.parametrize("name", list(PARSERS))
def test_defaults_are_spelled_one_way(name: str) -> None:
    text = PARSERS[name].format_help()
    assert not re.search(r"\(default [^:]", text), text
    assert not re.search(r"[;,] default", text), text


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_accepted_choice_is_in_the_help(name: str) -> None:
    parser = PARSERS[name]
    text = _flat(parser.format_help())
    for action in _shown_options(parser):
        accepted = [str(choice) for choice in action.choices or ()]
        for option in action.option_strings:
            accepted += ACCEPTED.get(option, ())
        for choice in accepted:
            assert re.search(rf"(?<![\w-]){re.escape(choice)}(?![\w-])", text), (
                f"{name} {action.option_strings[0]}: {choice!r} is not in the help")


@pytest.mark.parametrize("name", [name for name, parser in PARSERS.items()
                                  if any(option in ("--controller", "--controllers")
                                         for action in parser._actions
                                         for option in action.option_strings)])
def test_controller_choices_come_with_the_registry_sentence(name: str) -> None:
    text = _flat(PARSERS[name].format_help())
    for controller, sentence in CONTROLLER_DESCRIPTIONS.items():
        assert _flat(f"{controller} {sentence}") in text, controller


def test_the_three_timing_flags_are_one() -> None:
    for name, old in DEPRECATED_TIMING.items():
        parser = PARSERS[name]
        timing = [action for action in parser._actions if "--timing" in action.option_strings]
        assert len(timing) == 1, name
        hidden = [action for action in parser._actions if old in action.option_strings]
        assert hidden and hidden[0].help is argparse.SUPPRESS, name
        assert hidden[0].dest == timing[0].dest == "timing"
        help_text = parser.format_help()
        assert "--timing {lockstep,realtime}" in help_text
        for spelling in ("--mode", "--lockstep", "--realtime"):
            assert spelling not in help_text, (name, spelling)


@pytest.mark.parametrize(("name", "old", "expected"), [
    ("run", ["--lockstep"], "lockstep"),
    ("demo", ["--realtime"], "realtime"),
    ("pneusus-emulator", ["--mode", "realtime"], "realtime"),
])
def test_an_old_timing_spelling_still_works_and_says_it_is_deprecated(
        name: str, old: list[str], expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    if name == "pneusus-emulator":
        arguments = emulator_cli.build_parser().parse_args(old)
    else:
        needed = ["--config", "x.toml"] if name == "run" else []
        arguments = build_parser().parse_args([name, *needed, *old])
    assert arguments.timing == expected
    warning = capsys.readouterr().err
    assert f"{old[0]} is deprecated" in warning and f"use --timing {expected}" in warning


@pytest.mark.parametrize(("name", "default"), [
    ("run", "realtime"), ("demo", "lockstep"), ("pneusus-emulator", "lockstep")])
def test_timing_defaults(name: str, default: str) -> None:
    parser = PARSERS[name]
    action = next(a for a in parser._actions if "--timing" in a.option_strings)
    assert action.default == default


def test_a_bad_timing_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--config", "missing.toml", "--timing", "fast"]) == 2
    assert capsys.readouterr().err.strip() == (
        "pneusus-hil: error: --timing = 'fast': allowed: lockstep, realtime")


def test_both_commands_print_their_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_hil:
        main(["--version"])
    assert exit_hil.value.code == 0
    assert capsys.readouterr().out.strip() == f"pneusus-hil {package_version()}"
    with pytest.raises(SystemExit) as exit_emulator:
        emulator_cli.main(["--version"])
    assert exit_emulator.value.code == 0
    assert capsys.readouterr().out.strip() == f"pneusus-emulator {package_version()}"
    assert package_version()[0].isdigit()
