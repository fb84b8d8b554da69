"""``pneusus-hil sweep`` in this process: table, summary, figures, resume, failing runs."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from pneusus_hil.sweep.table import read_table
from tests.cli.conftest import run_in_process
from tests.sweep.conftest import BASE_SCENARIO, same_rows, write_spec

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

TINY = """
name = "tiny"
controllers = ["skyhook"]
rates_hz = [200.0]
""" + BASE_SCENARIO.format(duration=0.3) + """
[grid]
"road.speed_m_s" = [5.0, 10.0]
[monte_carlo]
samples = 2
seed = 5
[monte_carlo.axes]
"plant.valve_flow_gain_kg_s_v" = { distribution = "uniform", relative = 0.2 }
"""

DIVERGING = """
name = "diverging"
controllers = ["proposed", "proposed_paper_literal"]
rates_hz = [200.0]
[scenario]
base = "paper"
duration_s = 1.0
[grid]
"plant.valve_flow_gain_kg_s_v" = [0.0015, 0.0012]
"""
# proposed_paper_literal, the paper's law transcribed literally, diverges within 30 ms at 200 Hz
# (README): a run that diverges on every point of the grid.


def test_a_small_sweep_writes_parquet_csv_summary_and_figures_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec, out = write_spec(tmp_path, TINY), tmp_path / "out"
    first = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out))
    assert first.returncode == 0, first.stderr
    assert "running 8 runs on this process (serial)" in first.stderr
    assert "sweep tiny: 8/8 runs, 0 failed" in first.stderr and "ETA 0 s" in first.stderr
    assert first.stdout.splitlines()[-1].startswith("8 computed, 0 reused, 0 lost")
    rows = read_table(out / "sweep.parquet")
    assert len(rows) == 8
    assert [row["controller"] for row in rows[:2]] == ["passive", "skyhook"]
    for row in rows:
        assert row["status"] == "ok" and row["scenario.duration_s"] == 0.3
        assert row["axis.road.speed_m_s"] == row["scenario.road.speed_m_s"]
        assert math.isfinite(row["rms_acceleration_iso_wk_m_s2"])
        assert row["wall_time_s"] > 0.0 and len(row["key"]) == 64
        if row["controller"] == "passive":
            assert row["wk_change_vs_passive"] == 0.0
        else:
            partner = next(r for r in rows if r["label"] == row["label"]
                           and r["controller"] == "passive")
            assert row["wk_change_vs_passive"] == pytest.approx(
                row["rms_acceleration_iso_wk_m_s2"] / partner["rms_acceleration_iso_wk_m_s2"]
                - 1.0)
    with (out / "sweep.csv").open() as handle:
        table = list(csv.DictReader(handle))
    assert len(table) == 8 and set(table[0]) == set(rows[0])
    summary = (out / "summary.md").read_text()
    assert "| skyhook | 4 |" in summary and "## Worst runs per controller" in summary
    assert (out / "wk-change.png").read_bytes()[:8] == PNG_MAGIC
    assert (out / "wk-change-vs-plant.valve_flow_gain_kg_s_v.png").exists()
    again = run_in_process(capsys, "sweep", str(spec), "--out", str(out))
    assert again.returncode == 0
    assert again.stdout.splitlines()[-1].startswith("0 computed, 8 reused")
    assert "running" not in again.stderr  # no executor at all
    assert same_rows(read_table(out / "sweep.parquet"), rows)
    assert not same_rows(read_table(out / "sweep.parquet"), rows[::-1])


def test_sensor_path_rows_say_so_and_carry_the_estimation_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 0.8 s: the estimation errors are measured after the first 0.5 s
    spec = write_spec(tmp_path, TINY.replace("duration_s = 0.3", "duration_s = 0.8"))
    out = tmp_path / "out"
    result = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out),
                            "--sensor-path")
    assert result.returncode == 0, result.stderr
    assert "through the daemon's measurement path" in result.stderr
    rows = read_table(out / "sweep.parquet")
    assert len(rows) == 8
    for row in rows:
        sensors = row["controller"] != "passive"
        assert row["measurement_path"] == ("sensor_path" if sensors else "full_state")
        assert row["status"] == "ok" and math.isfinite(row["wk_change_vs_passive"])
        assert math.isfinite(row["body_velocity_estimation_error"]) == sensors


def test_max_runs_stops_early_and_the_same_command_finishes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec, out = write_spec(tmp_path, TINY), tmp_path / "out"
    part = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out),
                          "--max-runs", "3", "--batch-s", "0.01")
    assert part.returncode == 1
    statuses = [row["status"] for row in read_table(out / "sweep.parquet")]
    # It stops at the end of the batch that reaches 3 (the smallest batches hold one run each
    # from source, a few when the runs are compiled and estimated cheaper).
    done = statuses.count("ok")
    assert 3 <= done < 8 and statuses.count("pending") == 8 - done
    assert f"{8 - done} runs have no result yet" in part.stderr
    rest = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out))
    assert rest.returncode == 0
    assert rest.stdout.splitlines()[-1].startswith(f"{8 - done} computed, {done} reused")


def test_a_diverging_run_is_a_row_not_a_crashed_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec, out = write_spec(tmp_path, DIVERGING), tmp_path / "out"
    result = run_in_process(capsys, "sweep", str(spec), "--workers", "1", "--out", str(out))
    assert result.returncode == 0
    rows = {(row["label"], row["controller"]): row for row in read_table(out / "sweep.parquet")}
    assert len(rows) == 6
    assert rows[("p0", "proposed")]["status"] == "ok"
    assert rows[("p1", "proposed")]["status"] == "ok"
    bad = rows[("p1", "proposed_paper_literal")]
    assert bad["status"] == "diverged" and bad["scenario.plant.valve_flow_gain_kg_s_v"] == 0.0012
    assert 0.0 < bad["divergence_time_s"] < 1.0 and bad["divergence_reason"]
    assert math.isnan(bad["wk_change_vs_passive"])
    summary = (out / "summary.md").read_text()
    assert "| proposed_paper_literal | 2 | 0 | 0 |" in summary  # diverged / error / lost
    assert "`p1/proposed_paper_literal@200Hz` at" in summary
