"""One short lock-step demo per test session, shared by the telemetry, replay and report tests.

``pneusus-hil demo --duration-s 1`` runs broker, emulator and daemon as processes over the
loopback broker (127.0.0.1 only) in simulated time: a few seconds of wall time.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

DURATION_S = 1.0
RATE_HZ = 500
DEMO_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class DemoRun:
    """A finished demo: its output directory and what it printed."""

    out_dir: Path
    stdout: str
    stderr: str

    @property
    def recording(self) -> Path:
        return self.out_dir / "telemetry.rrd"

    @property
    def log(self) -> Path:
        return self.out_dir / "bus.log"

    @property
    def series_csv(self) -> Path:
        return self.out_dir / "emulator" / "emulator_series.csv"


_cache: dict[str, DemoRun] = {}


def run_demo(out_dir: Path, *extra: str,
             duration_s: float = DURATION_S) -> subprocess.CompletedProcess[str]:
    """``pneusus-hil demo --duration-s 1 --out OUT EXTRA...`` (output captured)."""
    return subprocess.run(
        [sys.executable, "-m", "pneusus_hil.cli", "demo", "--duration-s", str(duration_s),
         "--rate-hz", str(RATE_HZ), "--out", str(out_dir), *extra],
        capture_output=True, text=True, timeout=DEMO_TIMEOUT_S,
    )


def shared_demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    """The session's demo with the default file telemetry (run on first use)."""
    if "file" not in _cache:
        out_dir = tmp_path_factory.mktemp("demo")
        completed = run_demo(out_dir)
        assert completed.returncode == 0, completed.stderr
        _cache["file"] = DemoRun(out_dir, completed.stdout, completed.stderr)
    return _cache["file"]


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on (bound once, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])
