"""A viewer URL nobody listens on (a free loopback port): the demo run completes as usual,
each process reports its loss in one line, and the ride is the same as without telemetry.

What the probe costs in time is measured by ``benchmarks/telemetry_cost.py``, not asserted here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli.conftest import run_in_process
from tests.telemetry.demo_run import free_loopback_port, run_demo


@pytest.mark.slow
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
    # Lock-step is deterministic: a loop that had been held up by the absent viewer would have
    # missed answers and changed the ride. Both runs give the same plant, KPI for KPI.
    results = [json.loads((tmp_path / run / "emulator" / "emulator_kpis.json").read_text())
               for run in ("absent", "off")]
    assert results[0] == results[1]


@pytest.mark.parametrize("option, value", [("--telemetry", "carrier-pigeon"),
                                           ("--telemetry-url", "http://127.0.0.1:1")])
def test_bad_telemetry_options_are_one_line(tmp_path: Path, option: str, value: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    extra = [option, value] if option == "--telemetry" else ["--telemetry", "url", option, value]
    completed = run_in_process(capsys, "demo", "--out", str(tmp_path), *extra)
    assert completed.returncode == 2
    assert completed.stderr.strip().startswith(f"pneusus-hil: error: {option} = ")
    assert len(completed.stderr.strip().splitlines()) == 1
