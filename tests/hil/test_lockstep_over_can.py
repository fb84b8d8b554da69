"""Lock-step HIL over CAN reproduces the offline run (issue 4 acceptance).

The daemon and the emulator run as two processes on python-can's ``udp_multicast`` bus inside
a private network namespace the test creates (``unshare -n``), so no multicast ever reaches the
host's network. Both see simulated time only: the emulator advances one period per command.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference
from pneusus_hil.sim.scenario import paper_scenario

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

DURATION_S = 3.0
RATE_HZ = 500.0
NAMESPACE_SETUP = (
    "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
)


def _namespaces_available() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip is not installed"
    probe = subprocess.run(
        ["unshare", "-n", "sh", "-c", NAMESPACE_SETUP], capture_output=True, text=True, timeout=10
    )
    if probe.returncode != 0:
        return f"cannot create a private network namespace: {probe.stderr.strip()}"
    return None


@pytest.mark.netns
def test_lockstep_hil_over_udp_multicast_matches_the_offline_run(tmp_path: Path) -> None:
    reason = _namespaces_available()
    if reason:
        pytest.skip(reason)
    config = tmp_path / "daemon.toml"
    config.write_text(
        '[bus]\ninterface = "udp_multicast"\n\n'
        f'[daemon]\ncontroller = "proposed"\nrate_hz = {int(RATE_HZ)}\nauto_engage = true\n'
    )
    python = sys.executable
    script = (
        f"{NAMESPACE_SETUP} && "
        f"{python} -m pneusus_hil.cli run --timing lockstep --config {config} & daemon=$!; "
        f"{python} -m pneusus_hil.cli.emulator --interface udp_multicast --timing lockstep "
        f"--rate-hz {RATE_HZ:g} --duration-s {DURATION_S:g} --out {tmp_path / 'emulator'}; "
        "status=$?; kill $daemon; wait $daemon; exit $status"
    )
    completed = subprocess.run(
        ["unshare", "-n", "sh", "-c", script], capture_output=True, text=True, timeout=120
    )
    assert completed.returncode == 0, completed.stderr
    hil = json.loads((tmp_path / "emulator" / "emulator_kpis.json").read_text())
    scenario = paper_scenario()
    offline = run_hil_reference(scenario, "proposed", RATE_HZ, Codec.from_dbc(), DURATION_S)
    expected = compute_kpis(offline.series, kpi_settings_for(scenario), offline.divergence_time_s)
    for key, value in expected.items():
        measured = hil[key]
        if math.isnan(value):
            assert measured is None, key
            continue
        assert measured == pytest.approx(value, rel=0.01, abs=1e-9), key
    # Stronger than the 1 % the issue asks: in lock-step the two runs are the same numbers.
    assert hil["rms_acceleration_iso_wk_m_s2"] == pytest.approx(
        expected["rms_acceleration_iso_wk_m_s2"], rel=1e-9
    )
