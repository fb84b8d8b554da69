"""``pneusus-hil report RUN``: paper-figure PNGs and the KPI table of a recorded demo run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from pneusus_hil.cli import main
from pneusus_hil.sim.comparison import TABLE_KPIS, format_value
from tests.telemetry.demo_run import DemoRun, shared_demo

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = (
    "fig3_body_displacement.png", "fig4_tracking_error.png", "fig5_body_acceleration.png",
    "fig6_relative_suspension_deflection.png", "fig7_relative_tire_force.png",
    "fig8_valve_voltage.png", "fig9a_nussbaum_zeta.png", "fig9b_nussbaum_gain.png",
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    return shared_demo(tmp_path_factory)


@pytest.mark.slow
def test_report_writes_the_figures_and_the_kpi_table_of_the_run(
        demo: DemoRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "report"
    assert main(["report", str(demo.out_dir), "--out", str(out_dir)]) == 0
    output = capsys.readouterr().out
    for name in FIGURES:  # Fig. 9 from the recording's Nussbaum series
        path = out_dir / name
        assert path.read_bytes()[:8] == PNG_SIGNATURE, name
    kpis = json.loads((demo.out_dir / "emulator" / "emulator_kpis.json").read_text())
    assert "| KPI | proposed |" in output
    for key in TABLE_KPIS:
        value = kpis[key]
        cell = format_value(math.nan if value is None else float(value))
        assert f"| {key} | {cell} |" in output, key
    assert (out_dir / "kpis.md").read_text().count("| rms_body_displacement_m |") == 1


@pytest.mark.slow
def test_report_of_the_emulator_directory_alone(demo: DemoRun, tmp_path: Path) -> None:
    out_dir = tmp_path / "emulator-report"
    assert main(["report", str(demo.out_dir / "emulator"), "--out", str(out_dir)]) == 0
    assert (out_dir / "fig3_body_displacement.png").is_file()
    assert not (out_dir / "fig9a_nussbaum_zeta.png").exists(), "no recording, no Nussbaum"


def test_a_directory_without_results_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("pneusus-hil: error: RUN") and "\n" not in error
