"""Small sweep specs for the tests: runs of 0.3-1 s simulated at 200 Hz."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

BASE_SCENARIO = """
[scenario]
base = "bump"
duration_s = {duration}
road = {{ kind = "bump", amplitude_m = 0.04, length_m = 3.0, speed_m_s = 10.0, start_time_s = 0.1 }}
mass = {{ kind = "constant", value_kg = 550.0 }}
initial_state = {{ body_height_m = 0.0, bellow_pressure_pa = 0.0 }}
"""

GRID_20 = """
name = "twenty"
controllers = ["skyhook", "lqr", "cfc"]
rates_hz = [200.0]
""" + BASE_SCENARIO.format(duration=1.0) + """
[grid]
"road.speed_m_s" = { start = 5.0, stop = 25.0, count = 5 }
"""


def write_spec(directory: Path, text: str, name: str = "spec.toml") -> Path:
    """``text`` as a sweep file in ``directory``."""
    path = directory / name
    path.write_text(text)
    return path


def same_number(first: object, second: object) -> bool:
    """Equal, NaN equal to NaN, None equal to None."""
    if isinstance(first, float) and isinstance(second, float):
        return first == second or (math.isnan(first) and math.isnan(second))
    return first == second


@pytest.fixture
def grid_20(tmp_path: Path) -> Path:
    """A 5-point grid x (passive + 3 controllers) = 20 runs of 1 s at 200 Hz."""
    return write_spec(tmp_path, GRID_20)


def same_rows(first: list[dict], second: list[dict], ignore: tuple[str, ...] = ()) -> bool:
    """Equal tables (same columns, same values, NaN equal to NaN), ``ignore`` left out."""
    if len(first) != len(second):
        return False
    for one, other in zip(first, second, strict=True):
        if one.keys() != other.keys():
            return False
        for key in one:
            if key not in ignore and not same_number(one[key], other[key]):
                return False
    return True
