"""The command line: outputs of simulate and compare, and one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pneusus_hil.cli import main
from tests.cli.conftest import Completed, run_in_process

REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["simulate", "--controller", "fuzzy"], "controller = 'fuzzy': allowed: passive"),
        (["simulate", "--scenario", "moon"], "scenario = 'moon': allowed: paper"),
        (["simulate", "--rate-hz", "0"], "--rate-hz = '0': allowed: 50 to 20000 Hz"),
        (["simulate", "--rate-hz", "-500"], "--rate-hz = '-500'"),
        (["simulate", "--rate-hz", "fast"], "--rate-hz = 'fast': must be a number"),
        (["compare", "--controllers", "passive,hinf"], "--controllers = 'hinf'"),
        (["simulate", "--duration-s", "0"], "--duration-s = '0'"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_code_2(
    arguments: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    completed = run_in_process(capsys, *arguments)
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert expected in lines[0]
    assert "Traceback" not in completed.stderr


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[controller]\nk1 = -3.0\n", "controller.k1 = -3.0: allowed: >= 1e-06"),
        ("[controller]\nk1 = 'fast'\n", "controller.k1 = 'fast': must be a number"),
        ("[road]\nkind = 'sine'\namplitude_m = 2.0\n", "road.amplitude_m = 2.0"),
        ("[road]\nkind = 'gravel'\n",
         "road.kind = 'gravel': allowed: sine, flat, bump, step, iso8608"),
        ("[plant]\nunsprung_mas_kg = 60\n", "plant.unsprung_mas_kg = 60: unknown field"),
        ("duration_s = true\n", "duration_s = True: must be a number"),
        ("[controller.performance]\nrho_0_m = 0.001\n", "controller.performance"),
        ("this is = = not toml", "not valid TOML"),
    ],
)
def test_bad_scenario_files_name_the_file_field_value_and_range(
    tmp_path: Path, content: str, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(content)
    completed: Completed = run_in_process(capsys, "simulate", "--scenario", str(path),
                                          "--duration-s", "0.1")
    assert completed.returncode == 2, completed.stderr
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert expected in lines[0]
    assert str(path) in lines[0]


def test_simulate_writes_a_csv_and_reports_kpis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "simulate",
            "--controller",
            "cfc",
            "--duration-s",
            "0.5",
            "--rate-hz",
            "500",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    csv_path = tmp_path / "cfc.csv"
    header = csv_path.read_text().splitlines()[0].split(",")
    assert {"time_s", "body_height_m", "valve_voltage_v", "tracking_error_m"} <= set(header)
    assert len(csv_path.read_text().splitlines()) == 1 + 251
    assert "ppf_violation_samples" in capsys.readouterr().out


def test_simulate_reports_the_paper_literal_divergence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "simulate",
            "--controller",
            "proposed_paper_literal",
            "--duration-s",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    assert "diverged at t = " in capsys.readouterr().out


def test_example_scenario_file_runs(tmp_path: Path) -> None:
    code = main(
        [
            "simulate",
            "--scenario",
            str(REPOSITORY / "scenarios" / "example.toml"),
            "--duration-s",
            "0.5",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0


@pytest.mark.slow
def test_compare_writes_table_json_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["compare", "--duration-s", "1", "--rate-hz", "500", "--out", str(tmp_path)])
    assert code == 0
    output = capsys.readouterr().out
    assert "| rms_acceleration_iso_wk_m_s2 |" in output and "wall time" in output
    kpis = json.loads((tmp_path / "kpis.json").read_text())
    assert set(kpis) == {"passive", "backstepping", "cfc", "ppf", "proposed"}
    assert "ppf_violation_samples" in kpis["proposed"]
    assert (tmp_path / "kpis.md").read_text().count("\n|") >= 10
    assert len(list(tmp_path.glob("*.png"))) >= 7
