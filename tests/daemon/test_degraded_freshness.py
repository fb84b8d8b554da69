"""A freshness store that cannot be written refuses requests, and accepts them again once it can.

Pure core (simulated time) with the service's :class:`FreshnessPersistence` as its store hook.
"""

from __future__ import annotations

from pathlib import Path

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    FaultFlag,
    SensorFrame,
)
from pneusus_hil.can.secoc import RequestSender, RequestVerifier, SecOcKey
from pneusus_hil.daemon.authentication import FreshnessStore
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.resilient_io import FreshnessPersistence
from pneusus_hil.daemon.state_machine import StateMachineSettings

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c"))
PERIOD_S = 0.002


def test_requests_are_refused_while_the_store_is_not_writable(tmp_path: Path) -> None:
    missing = tmp_path / "not-yet" / "freshness.json"
    lines: list[str] = []
    persistence = FreshnessPersistence(FreshnessStore(missing, KEY.key_id), lines.append)
    core = DaemonCore(CoreSettings(rate_hz=500.0,
                                   state_machine=StateMachineSettings(auto_engage=False)),
                      CODEC, RequestVerifier(CODEC, KEY), persistence)
    sensors = FramePacker(CODEC)
    sender = RequestSender(CODEC, KEY)
    states: list[DaemonState] = []
    for k in range(400):
        t_s = k * PERIOD_S
        if k == 200:
            missing.parent.mkdir()  # the store becomes writable
        if k % 25 == 0:
            core.iterate(t_s, sender.pack(True, ControllerSelection.PROPOSED))
        out = core.iterate(t_s, sensors.pack(SensorFrame(0.01, 0.0, 2000.0)))
        states.append(out[0].daemon_state)
        if k == 150:
            assert core.fault_flags & FaultFlag.REQUEST_TIMEOUT
    assert DaemonState.ACTIVE not in states[:200]  # never engaged on an unpersisted request
    assert DaemonState.ACTIVE in states[200:]  # engaged once the store could be written
    assert core.counters.requests_unpersisted == 8  # requests at k = 0, 25, ..., 175
    assert len(lines) == 2 and "not writable" in lines[0] and "writable again" in lines[1]
    assert FreshnessStore(missing, KEY.key_id).load() == core.verifier.latest_freshness_value
