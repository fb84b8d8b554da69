"""Lock-step HIL over CAN reproduces the offline run (issue 4 acceptance), on both plants.

The daemon and the emulator run as two processes on python-can's ``udp_multicast`` bus inside
a private network namespace the test creates (``unshare -n``), so no multicast ever reaches the
host's network. Both see simulated time only: the emulator advances one period per command.

On the physical corner (``pneusus-emulator --plant physical``: the paper scenario's road, load
and start on the physical plant, its sensors with lag and noise, the gauge pressure on the
wire) the daemon is configured with ``[static_pressure] mode = "estimated"`` and the corner's
data, as :func:`pneusus_hil.sim.scenario.daemon_static_pressure` gives them to the offline
reference, and with the corner's height-sensor noise (``[estimator]`` and ``[validator]``
``height_noise_m``, :func:`pneusus_hil.sim.scenario.daemon_height_noise_tables`), as the
offline reference is told it.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.sim.comparison import kpi_settings_for, plant_kpis
from pneusus_hil.sim.hil_reference import run_hil_reference
from pneusus_hil.sim.scenario import (
    daemon_height_noise_tables,
    daemon_static_pressure_table,
    paper_scenario,
    with_plant_model,
)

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
@pytest.mark.parametrize("plant", ["paper", "physical"])
def test_lockstep_hil_over_udp_multicast_matches_the_offline_run(
        tmp_path: Path, plant: str) -> None:
    reason = _namespaces_available()
    if reason:
        pytest.skip(reason)
    scenario = with_plant_model(paper_scenario(), plant)
    config = tmp_path / "daemon.toml"
    config.write_text(
        '[bus]\ninterface = "udp_multicast"\n\n'
        f'[daemon]\ncontroller = "proposed"\nrate_hz = {int(RATE_HZ)}\nauto_engage = true\n\n'
        + daemon_static_pressure_table(scenario) + "\n" + daemon_height_noise_tables(scenario)
    )
    python = sys.executable
    script = (
        f"{NAMESPACE_SETUP} && "
        f"{python} -m pneusus_hil.cli run --timing lockstep --config {config} & daemon=$!; "
        f"{python} -m pneusus_hil.cli.emulator --interface udp_multicast --timing lockstep "
        f"--plant {plant} "
        f"--rate-hz {RATE_HZ:g} --duration-s {DURATION_S:g} --out {tmp_path / 'emulator'}; "
        "status=$?; kill $daemon; wait $daemon; exit $status"
    )
    completed = subprocess.run(
        ["unshare", "-n", "sh", "-c", script], capture_output=True, text=True, timeout=120
    )
    assert completed.returncode == 0, completed.stderr
    hil = json.loads((tmp_path / "emulator" / "emulator_kpis.json").read_text())
    recorded = np.genfromtxt(tmp_path / "emulator" / "emulator_series.csv", delimiter=",",
                             names=True)
    offline = run_hil_reference(scenario, "proposed", RATE_HZ, Codec.from_dbc(), DURATION_S)
    assert offline.divergence_time_s is None
    # The emulator knows the plant only: its KPIs are those of its recorded plant columns,
    # the funnel ones against the scenario's funnel. The offline run's own KPIs judge the funnel
    # the controller reports, which the proposed controller re-plans on the physical corner
    # (179 times in these 3 s; not once on the paper plant), so they are compared there only.
    plant_columns = {name: offline.series[name] for name in recorded.dtype.names}
    expected = plant_kpis(plant_columns, scenario, offline.divergence_time_s)
    if plant == "paper":
        assert compute_kpis(offline.series, kpi_settings_for(scenario),
                            offline.divergence_time_s) == pytest.approx(expected, nan_ok=True)
    for key, value in expected.items():
        measured = hil[key]
        if math.isnan(value):
            assert measured is None, key
            continue
        assert measured == pytest.approx(value, rel=0.01, abs=1e-9), key
    # Stronger than the 1 % the issue asks: in lock-step the two runs are the same numbers,
    # every recorded value of every plant column (the CSV keeps 17 digits).
    for name, values in plant_columns.items():
        np.testing.assert_array_equal(recorded[name], values, err_msg=name)
    assert hil["rms_acceleration_iso_wk_m_s2"] == pytest.approx(
        expected["rms_acceleration_iso_wk_m_s2"], rel=1e-9
    )
