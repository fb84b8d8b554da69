"""Shared fixtures of the plant emulator tests."""

from __future__ import annotations

import pytest

from pneusus_hil.can.codec import Codec


@pytest.fixture(scope="session")
def codec() -> Codec:
    """The project codec (loaded once)."""
    return Codec.from_dbc()
