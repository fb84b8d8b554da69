"""Shared fixtures of the plant emulator tests."""

from __future__ import annotations

import pytest

from plant_emulator.core import EmulatorCore
from pneusus_hil.can.codec import Codec
from pneusus_hil.sim.comparison import plant_kpis


@pytest.fixture(scope="session")
def codec() -> Codec:
    """The project codec (loaded once)."""
    return Codec.from_dbc()


def kpis_of(core: EmulatorCore) -> dict[str, float]:
    """The KPIs of an emulator core's recorded true states (as the emulator CLI writes them)."""
    return plant_kpis(core.series(), core.scenario, core.divergence_time_s)
