"""The built wheel works outside the checkout: DBC, scenarios and deploy files are inside it.

Builds the wheel, installs it (with its declared dependencies, from the package index or pip's
cache) into a fresh virtual environment and runs the commands a new user runs first, from a
folder outside any checkout.
"""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(command: list[str], cwd: Path, timeout_s: float) -> subprocess.CompletedProcess[str]:
    environment = {key: value for key, value in os.environ.items()
                   if key not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout_s,
                          env=environment)


def test_packaged_files_are_the_repository_sources() -> None:
    data = REPO / "pneusus_hil" / "data"
    assert filecmp.cmp(data / "pneusus.dbc", REPO / "dbc" / "pneusus.dbc", shallow=False)
    for name in ("scenarios", "deploy"):
        assert (data / name).resolve() == (REPO / name).resolve()


@pytest.mark.slow
def test_the_wheel_runs_its_commands_outside_the_checkout(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels),
                  str(REPO)], tmp_path, 300)
    assert built.returncode == 0, built.stderr
    (wheel,) = wheels.glob("pneusus_hil-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for shipped in ("pneusus_hil/data/pneusus.dbc", "pneusus_hil/data/scenarios/example.toml",
                    "pneusus_hil/data/deploy/config/ecu.toml",
                    "pneusus_hil/data/deploy/pneusus-hil.service"):
        assert shipped in names
    assert any(name.endswith("licenses/LICENSE") for name in names)

    environment = tmp_path / "venv"
    assert _run([sys.executable, "-m", "venv", str(environment)], tmp_path, 120).returncode == 0
    python = environment / "bin" / "python"
    installed = _run([str(python), "-m", "pip", "install", "-q", str(wheel)], tmp_path, 900)
    assert installed.returncode == 0, installed.stderr[-2000:]

    outside = tmp_path / "somewhere-else"
    outside.mkdir()
    report = _run([str(environment / "bin" / "pneusus-hil"), "dbc-report"], outside, 120)
    assert report.returncode == 0, report.stderr
    assert "CornerSensor" in report.stdout and str(environment) in report.stdout
    copied = _run([str(environment / "bin" / "pneusus-hil"), "examples", "all", "--out", "x"],
                  outside, 60)
    assert copied.returncode == 0, copied.stderr
    assert (outside / "x" / "deploy" / "config" / "ecu.toml").is_file()
    assert (outside / "x" / "scenarios" / "example.toml").is_file()
    helped = _run([str(environment / "bin" / "pneusus-emulator"), "--help"], outside, 60)
    assert helped.returncode == 0 and "--scenario" in helped.stdout
    demo = _run([str(environment / "bin" / "pneusus-hil"), "demo", "--duration-s", "1",
                 "--telemetry", "off"], outside, 300)
    assert demo.returncode == 0, demo.stderr[-2000:]
    assert "rms_acceleration_iso_wk_m_s2" in demo.stdout
    assert (outside / "out" / "demo" / "bus.log").stat().st_size > 0
