"""Fixtures of the CAN layer tests: the project DBC, its codec and the venv's tools."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec

REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def dbc_path() -> Path:
    """Absolute path of dbc/pneusus.dbc."""
    path = REPOSITORY / "dbc" / "pneusus.dbc"
    assert path.resolve() == DEFAULT_DBC_PATH.resolve()  # the packaged DBC is this file
    return path


@pytest.fixture(scope="session")
def codec(dbc_path: Path) -> Codec:
    """The codec of the project DBC."""
    return Codec.from_dbc(dbc_path)


@pytest.fixture(scope="session")
def cantools_command() -> str:
    """The stock cantools command line of the interpreter running the tests."""
    command = Path(sys.executable).with_name("cantools")
    if not command.exists():
        pytest.fail(f"cantools command not found next to {sys.executable}")
    return str(command)
