"""``pneusus-hil bound``, ``sizing`` and the ``--bound`` options from the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.cli.conftest import run_in_process


def test_bad_options_are_one_line_errors(capsys) -> None:
    for arguments, text in (
        (("bound", "--constrain", "rsd,foo"), "--constrain"),
        (("bound", "--time-limit-s", "-1"), "--time-limit-s"),
        (("bound", "--controllers", "nope"), "nope"),
        (("suite", "--quick", "--heatmap", "share"), "needs --bound"),
        (("sizing", "--valve-flow-gain", "0.001,x"), "--valve-flow-gain"),
        (("sizing", "--valve-flow-gain", "0.001", "--valve-voltage-limit", "0"),
         "--valve-voltage-limit"),
    ):
        completed = run_in_process(capsys, *arguments)
        assert completed.returncode == 2
        assert text in completed.stderr and completed.stderr.count("\n") == 1


def test_a_time_limit_is_exit_1_and_no_bound(capsys, tmp_path) -> None:
    completed = run_in_process(capsys, "bound", "--scenario", "bump", "--duration-s", "0.5",
                               "--time-limit-s", "0.001", "--bound-compile", "no",
                               "--controllers", "skyhook", "--out", str(tmp_path))
    assert completed.returncode == 1
    last = completed.stderr.strip().splitlines()[-1]
    assert last.startswith("pneusus-hil: bound: IPOPT hit the time limit")
    assert "no bound" in last
    assert completed.stdout == ""
    assert not (tmp_path / "bound.json").exists()


@pytest.mark.slow
def test_bound_writes_the_optimal_run(capsys, tmp_path) -> None:
    completed = run_in_process(capsys, "bound", "--scenario", "bump", "--duration-s", "2",
                               "--out", str(tmp_path))
    assert completed.returncode == 0, completed.stderr
    assert "not a proof" in completed.stdout and "IPOPT Solve_Succeeded" in completed.stdout
    assert "warm start:" in completed.stderr  # progress on stderr
    summary = json.loads((tmp_path / "bound.json").read_text())
    assert summary["improved_on_warm_start"] is True
    data = np.genfromtxt(tmp_path / "bound.csv", delimiter=",", names=True)
    assert data.size == 401  # 2 s at 200 Hz, both ends
    assert np.all(np.abs(data["valve_voltage_v"]) <= 10.0)
    wk = summary["bound"]["rms_acceleration_iso_wk_m_s2"]
    assert wk < min(kpis["rms_acceleration_iso_wk_m_s2"]
                    for name, kpis in summary["controllers"].items()
                    if name not in summary["diverged"])
    assert (tmp_path / "bound.png").stat().st_size > 10_000


@pytest.mark.slow
def test_compare_with_the_bound_adds_its_column_and_the_shares(capsys, tmp_path) -> None:
    completed = run_in_process(capsys, "compare", "--scenario", "bump", "--rate-hz", "200",
                               "--duration-s", "2", "--controllers", "passive,skyhook",
                               "--bound", "--out", str(tmp_path))
    assert completed.returncode == 0, completed.stderr
    kpis = json.loads((tmp_path / "kpis.json").read_text())
    assert list(kpis) == ["passive", "skyhook", "bound"]
    assert kpis["passive"]["share_of_achievable_improvement"] == 0.0
    share = kpis["skyhook"]["share_of_achievable_improvement"]
    wk = {name: values["rms_acceleration_iso_wk_m_s2"] for name, values in kpis.items()}
    assert share == pytest.approx((wk["passive"] - wk["skyhook"]) / (wk["passive"] - wk["bound"]))
    assert "share_of_achievable_improvement" in completed.stdout
    assert (tmp_path / "bound" / "bound.md").exists()


@pytest.mark.slow
def test_sizing_a_bigger_valve_never_worsens_the_bound(capsys, tmp_path) -> None:
    """Twice the flow gain contains every flow of the smaller valve: its bound must not be
    worse (a local optimum could be; it would be a finding)."""
    completed = run_in_process(capsys, "sizing", "--scenario", "bump", "--duration-s", "2",
                               "--valve-flow-gain", "0.0015,0.003", "--controllers",
                               "skyhook,lqr", "--out", str(tmp_path))
    assert completed.returncode == 0, completed.stderr
    points = json.loads((tmp_path / "sizing.json").read_text())
    assert [p["flow_gain_kg_s_v"] for p in points] == [0.0015, 0.003]
    small, large = (p["bound_wk_m_s2"] for p in points)
    assert math.isfinite(small) and large <= small * 1.001
    assert points[0]["passive_wk_m_s2"] == pytest.approx(points[1]["passive_wk_m_s2"])
    assert set(points[0]["controller_wk_m_s2"]) == {"skyhook", "lqr"}
    assert (tmp_path / "sizing.png").exists()
    assert "-50 % against passive" in completed.stdout
