"""Running the command line in process, as a test user would from a shell."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pneusus_hil.cli import main


@dataclass(frozen=True)
class Completed:
    """What a command printed and its exit code."""

    returncode: int
    stdout: str
    stderr: str


def run_in_process(capsys: pytest.CaptureFixture[str], *arguments: str) -> Completed:
    """``pneusus-hil ARGUMENTS...`` called in this process (no interpreter start-up)."""
    capsys.readouterr()
    code = main(list(arguments))
    captured = capsys.readouterr()
    return Completed(code, captured.out, captured.err)
