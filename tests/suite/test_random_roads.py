"""The shipped random-road suites (README, "The estimator on rough roads", bump stops; "Open
problems") are what ``benchmarks/random_roads.py`` writes from the seed in their headers, and
every case is one a suite reads."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from pneusus_hil.suite.definition import load_suite

REPOSITORY = Path(__file__).resolve().parents[2]
SCRIPT = REPOSITORY / "benchmarks" / "random_roads.py"


@pytest.mark.parametrize("file_name", ["suite-random.toml", "suite-random-physical.toml"])
def test_a_shipped_random_suite_is_reproduced_by_the_command_in_its_header(
        file_name: str) -> None:
    path = REPOSITORY / "scenarios" / file_name
    text = path.read_text()
    command = re.search(r"random_roads\.py (--seed \d+ --cases \d+ --plant \w+)", text)
    assert command is not None
    written = subprocess.run([sys.executable, str(SCRIPT), *command.group(1).split()],
                             capture_output=True, text=True, check=True, cwd=REPOSITORY)
    assert written.stdout == text
    suite = load_suite(path)
    assert len(suite.cases) == int(command.group(1).split()[3])
    assert {case.group for case in suite.cases} <= {"sine", "bump", "pothole", "step", "hump",
                                                    "iso"}


def test_a_bad_case_count_is_refused_with_the_allowed_range() -> None:
    result = subprocess.run([sys.executable, str(SCRIPT), "--cases", "0"],
                            capture_output=True, text=True, cwd=REPOSITORY)
    assert result.returncode == 2
    assert "--cases = 0: allowed 1..10000" in result.stderr
