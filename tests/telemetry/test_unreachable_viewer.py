"""A viewer URL nobody listens on (a free loopback port): the demo run completes as usual,
each process reports its loss in one line, and the loop is not slowed down.

The strict timing comparison (within 10 %) is measured by ``benchmarks/telemetry_cost.py``;
here the bound is loose because one short run on a shared CI machine is noisy.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.telemetry.demo_run import free_loopback_port, run_demo

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

LOOP_TIMING = re.compile(r"loop timing: handling p50 (\d+) us")


def _p50_us(stdout: str) -> float:
    match = LOOP_TIMING.search(stdout)
    assert match, stdout
    return float(match.group(1))


def test_an_absent_viewer_costs_the_rows_not_the_run(tmp_path: Path) -> None:
    url = f"rerun+http://127.0.0.1:{free_loopback_port()}/proxy"
    absent = run_demo(tmp_path / "absent", "--telemetry", "url", "--telemetry-url", url)
    assert absent.returncode == 0, absent.stderr
    assert "daemon stopped: 501 control steps" in absent.stdout
    for output in (absent.stdout, absent.stderr):  # the daemon's and the emulator's line
        lost = [line for line in output.splitlines() if "rows lost" in line]
        assert len(lost) == 1, output
        assert f"(url {url}: viewer not reachable:" in lost[0]
    assert (tmp_path / "absent" / "emulator" / "emulator_kpis.json").is_file()
    off = run_demo(tmp_path / "off", "--telemetry", "off")
    assert off.returncode == 0, off.stderr
    assert "telemetry:" not in off.stdout
    assert _p50_us(absent.stdout) <= 1.5 * _p50_us(off.stdout) + 50.0


@pytest.mark.parametrize("option, value", [("--telemetry", "carrier-pigeon"),
                                           ("--telemetry-url", "http://127.0.0.1:1")])
def test_bad_telemetry_options_are_one_line(tmp_path: Path, option: str, value: str) -> None:
    extra = [option, value] if option == "--telemetry" else ["--telemetry", "url", option, value]
    completed = run_demo(tmp_path, *extra)
    assert completed.returncode == 2
    assert completed.stderr.strip().startswith(f"pneusus-hil: error: {option} = ")
    assert len(completed.stderr.strip().splitlines()) == 1
