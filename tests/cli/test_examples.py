"""``pneusus-hil examples`` lists, prints and copies the shipped files (in process)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneusus_hil.cli import main

REPO = Path(__file__).resolve().parents[2]


def test_lists_every_shipped_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["examples"]) == 0
    listed = capsys.readouterr().out.split()
    assert "pneusus.dbc" in listed and "scenarios/example.toml" in listed
    assert "deploy/config/ecu.toml" in listed and "deploy/pneusus-hil.service" in listed


def test_prints_one_and_copies_all(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["examples", "deploy/config/ecu.toml"]) == 0
    assert capsys.readouterr().out == (REPO / "deploy" / "config" / "ecu.toml").read_text()
    assert main(["examples", "all", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "pneusus.dbc").read_bytes() == (REPO / "dbc" / "pneusus.dbc").read_bytes()
    assert (tmp_path / "deploy" / "setup-can0.sh").is_file()


@pytest.mark.parametrize(("argv", "message"), [
    (["examples", "nope.toml"], "NAME = 'nope.toml'"),
    (["examples", "pneusus.dbc", "scenarios/faults.toml"], "--out = None: required"),
])
def test_bad_names_are_one_line(argv: list[str], message: str,
                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1
