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


@pytest.mark.parametrize("file_name", ["suite-random.toml", "suite-random-physical.toml",
                                       "suite-moving-start.toml",
                                       "suite-moving-start-physical.toml"])
def test_a_shipped_random_suite_is_reproduced_by_the_command_in_its_header(
        file_name: str) -> None:
    path = REPOSITORY / "scenarios" / file_name
    text = path.read_text()
    command = re.search(
        r"random_roads\.py (--seed \d+ --cases \d+ --plant \w+(?: --moving-start)?)", text)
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


def test_a_moving_start_moves_only_the_initial_states() -> None:
    """The same seed draws the same roads, loads and durations; only the start differs, and
    each lies in the documented ranges."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        from random_roads import random_suite
    finally:
        sys.path.remove(str(SCRIPT.parent))
    at_rest, moving = random_suite(5, 12, "paper"), random_suite(5, 12, "paper", True)
    strip = lambda text: [line for line in text.splitlines()  # noqa: E731
                          if not line.startswith(("#", "name = \"random", "initial_state"))]
    assert strip(at_rest) == strip(moving)
    starts = re.findall(r"body_height_m = (\S+), body_velocity_m_s = (\S+), .*"
                        r"bellow_pressure_pa = (\S+) }", moving)
    assert len(starts) == 12
    for height, velocity, pressure in starts:
        assert abs(float(height)) <= 0.05 and abs(float(velocity)) <= 0.3
        assert abs(float(pressure.rstrip(","))) <= 0.5e5
    assert any(float(height) != 0.0 for height, _, _ in starts)
