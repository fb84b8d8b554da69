"""Two processes over udp_multicast inside a private network namespace created by the test."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

SCRIPT = Path(__file__).with_name("udp_netns_pair.py")
REPOSITORY = Path(__file__).resolve().parents[2]
FRAME_COUNT = 40
NAMESPACE_SETUP = ("ip link set lo up && ip link set lo multicast on "
                   "&& ip route add 224.0.0.0/4 dev lo")


def namespace_unavailable_reason() -> str | None:
    """Why ``unshare -n`` cannot create a network namespace here, or ``None`` if it can."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip (util-linux, iproute2) not installed"
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True,
                           timeout=30, check=False)
    if probe.returncode != 0:
        return f"unshare -n cannot create a network namespace: {probe.stderr.strip()}"
    return None


@pytest.mark.netns
def test_two_processes_exchange_e2e_frames_over_udp_multicast() -> None:
    reason = namespace_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    python = shlex.quote(sys.executable)
    command = (f"{NAMESPACE_SETUP} && exec {python} {shlex.quote(str(SCRIPT))} "
               f"parent 43113 {FRAME_COUNT}")
    environment = dict(os.environ)
    environment["PYTHONPATH"] = os.pathsep.join(
        [str(REPOSITORY), *filter(None, [environment.get("PYTHONPATH")])])
    result = subprocess.run(["unshare", "-n", "sh", "-c", command], capture_output=True,
                            text=True, timeout=90, check=False, env=environment, cwd=REPOSITORY)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["child_returncode"] == 0, report["child_stderr"]
    replies = report["replies"]
    assert len(replies) == FRAME_COUNT
    for index, (sensor_counter, voltage_v, sent_counter) in enumerate(replies):
        assert sensor_counter == sent_counter == (index + 1) % 16
        assert voltage_v == pytest.approx(0.1 * index, abs=1e-9)
    assert report["accepted"] == FRAME_COUNT and report["failures"] == 0
    # udp_multicast delivers every frame to its sender too; the monitor ignores them.
    assert report["ignored_own_frames"] == FRAME_COUNT
