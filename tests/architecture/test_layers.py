"""The import-linter contracts hold, and they are not vacuous: a wrong-way import breaks them.

The contracts live in ``pyproject.toml`` (``[tool.importlinter]``); the test command runs
``lint-imports`` on the tree. Here a copy of the packages gets one deliberately wrong import
per contract, and ``lint-imports`` on the copy must fail naming the contract and the import.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _copy_tree(destination: Path) -> Path:
    for name in ("pneusus_hil", "plant_emulator"):
        shutil.copytree(REPO / name, destination / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", destination / "pyproject.toml")
    return destination


def _lint(tree: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=tree, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(tree), "PATH": ""})


@pytest.mark.slow
def test_the_tree_keeps_every_contract(tmp_path: Path) -> None:
    result = _lint(_copy_tree(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("pneusus_hil/control/nussbaum.py", "import pneusus_hil.sim.scenario",
         "One-way layers"),
        ("plant_emulator/road.py", "import pneusus_hil.daemon.core", "One-way layers"),
        ("pneusus_hil/daemon/timing.py", "import plant_emulator.model",
         "The ECU daemon never loads the plant model"),
        ("pneusus_hil/control/saturation.py", "import time", "Controllers are pure"),
    ],
)
def test_a_wrong_way_import_breaks_a_contract(tmp_path: Path, module: str, line: str,
                                              contract: str) -> None:
    tree = _copy_tree(tmp_path)
    target = tree / module
    target.write_text(target.read_text() + f"\n{line}  # deliberately wrong\n")
    result = _lint(tree)
    assert result.returncode != 0
    broken = result.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken and line.split()[-1] in broken
