"""``pneusus-hil run`` refuses bad input in one line; ``pneusus-hil demo`` closes the loop."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli.conftest import run_in_process

REPOSITORY = Path(__file__).resolve().parents[2]


def run_cli(*arguments: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pneusus_hil.cli", *arguments],
        capture_output=True,
        text=True,
        cwd=REPOSITORY,
        timeout=timeout_s,
    )


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (None, "no such file"),
        ('[daemon]\ndbc = "missing.dbc"\n', "daemon.dbc"),
        ('[bus]\ninterface = "socketcan"\nchannel = "can7"\n', "can7"),
        ('[bus]\ninterface = "flexray"\n', "bus.interface = 'flexray'"),
        ("[daemon]\nrate_hz = 333\n", "daemon.rate_hz = 333"),
        ('[daemon]\ncontroller = "fuzzy"\n', "daemon.controller = 'fuzzy'"),
        ("[safety]\nvoltage_limit_v = 50\n", "safety.voltage_limit_v = 50"),
    ],
)
def test_run_with_bad_input_prints_one_line_and_exits_non_zero(
    tmp_path: Path, content: str | None, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "daemon.toml"
    if content is not None:
        config.write_text(content)
    completed = run_in_process(capsys, "run", "--config", str(config), "--duration-s", "0.2")
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert expected in lines[0]
    assert "Traceback" not in completed.stderr


@pytest.mark.slow
def test_demo_runs_broker_emulator_and_daemon_as_processes(tmp_path: Path) -> None:
    completed = run_cli("demo", "--duration-s", "1", "--out", str(tmp_path), timeout_s=120.0)
    assert completed.returncode == 0, completed.stderr
    assert "ppf_violation_samples" in completed.stdout
    assert "candump log:" in completed.stdout
    kpis = json.loads((tmp_path / "emulator" / "emulator_kpis.json").read_text())
    assert kpis["duration_s"] == pytest.approx(1.0)
    assert kpis["ppf_violation_samples"] == 0
    log_lines = (tmp_path / "bus.log").read_text().splitlines()
    assert sum(" 100#" in line for line in log_lines) >= 500  # every sensor frame recorded
    assert sum(" 110#" in line for line in log_lines) >= 500  # and every command


PATH = re.compile(r"(?<![\w.])(/[^\s:,()]+)")


@pytest.mark.slow
def test_every_path_the_demo_prints_exists_and_it_says_how_to_get_the_figures(
        tmp_path_factory: pytest.TempPathFactory) -> None:
    from tests.telemetry.demo_run import shared_demo

    demo = shared_demo(tmp_path_factory)
    printed = PATH.findall(demo.stdout + demo.stderr)
    assert printed, demo.stdout
    for path in printed:
        path = path.rstrip("/.")
        if path.startswith(str(demo.out_dir)) or path.endswith("/rerun"):
            assert Path(path).exists(), f"printed but missing: {path}"
    assert f"pneusus-hil report {demo.out_dir}" in demo.stdout
    assert f"pneusus-hil replay {demo.out_dir / 'bus.log'}" in demo.stdout
    assert not re.search(r"\d+ overruns", demo.stdout)  # lock-step: step time instead
    assert "step time p50" in demo.stdout
    for group in ("comfort:", "tracking:", "suspension:", "valve:", "run:"):
        assert f"\n{group} " in demo.stdout, group


@pytest.mark.slow
def test_a_demo_whose_daemon_dies_ends_at_once_with_its_last_line(tmp_path: Path) -> None:
    import os
    import signal
    import time

    demo = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.cli", "demo", "--out", str(tmp_path),
         "--telemetry", "off"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPOSITORY)
    assert demo.stderr is not None
    line = ""
    while "daemon pid" not in line:
        line = demo.stderr.readline()
        assert line, "the demo ended before it started the daemon"
    daemon_pid = int(line.split("daemon pid")[1].split()[0])
    time.sleep(2.0)  # mid-run: the 10 s scenario takes longer than this
    os.kill(daemon_pid, signal.SIGKILL)
    killed_at = time.monotonic()
    _, rest = demo.communicate(timeout=60)
    ended_after_s = time.monotonic() - killed_at
    assert demo.returncode == 1
    assert "the daemon stopped during the run (exit code -9)" in rest
    assert ended_after_s < 5.0
