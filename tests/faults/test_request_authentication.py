"""Authenticated supervisor requests: CMAC vectors, cantools layout, forgery, replay, restart."""

from __future__ import annotations

import dataclasses
import os
import random
import re
from pathlib import Path

import pytest
from cantools.autosar import secoc as cantools_secoc
from cantools.database.can import Message
from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics
from cantools.database.can.formats.arxml.secoc_properties import AutosarSecOCProperties

from plant_emulator.faults import Delivery
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    FaultFlag,
    SensorFrame,
    SupervisorRequest,
)
from pneusus_hil.can.secoc import (
    MAXIMUM_FRESHNESS_VALUE,
    RequestSender,
    RequestVerifier,
    SecOcKey,
    Verdict,
    authenticator_data,
)
from pneusus_hil.daemon.authentication import FreshnessStore, load_key, open_request_verifier
from pneusus_hil.daemon.config import SecuritySettings, daemon_config_from_mapping
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.service import run_daemon
from pneusus_hil.daemon.state_machine import StateMachineSettings
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from pneusus_hil.errors import ConfigError
from tests.cli.conftest import run_in_process

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c"))
OTHER_KEY = SecOcKey(bytes(16))
PROPOSED = ControllerSelection.PROPOSED
REQUEST_ID = CODEC.spec(SupervisorRequest).arbitration_id
REPO = Path(__file__).resolve().parents[2]

NO_STUCK_CHECK = StuckReadingSettings(body_height_time_s=0.0, bellow_pressure_time_s=0.0)


def _data(message) -> bytes:
    return bytes(message.data)


def _decode(data: bytes) -> SupervisorRequest:
    request = CODEC.decode(REQUEST_ID, data)
    assert isinstance(request, SupervisorRequest)
    return request


# --- the primitive and the layout ------------------------------------------------------------


@pytest.mark.parametrize(
    ("message", "mac"),
    [  # RFC 4493, section 4, AES-128 key 2b7e1516...
        ("", "bb1d6929e95937287fa37d129b756746"),
        ("6bc1bee22e409f96e93d7e117393172a", "070a16b46b4d4144f79bdd9dd04a287c"),
        ("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e5130c81c46a35ce411",
         "dfa66747de9ae63030ca32611497c827"),
    ],
)
def test_cmac_matches_the_rfc_4493_vectors(message: str, mac: str) -> None:
    assert KEY.cmac(bytes.fromhex(message)).hex() == mac


def test_the_key_is_never_shown() -> None:
    assert "2b7e" not in repr(KEY) and KEY.key_id in repr(KEY)
    with pytest.raises(ValueError, match="16 bytes"):
        SecOcKey(bytes(15))


@pytest.mark.parametrize("counter", [1, 7, 15])
def test_the_frame_layout_is_cantools_secoc_byte_for_byte(counter: int) -> None:
    """cantools' apply_authenticator on bytes 1..7 gives the same bytes as our sender."""
    freshness = 0x01020304 + counter
    request = SupervisorRequest(True, ControllerSelection.CFC, counter=counter)
    ours = CODEC.encode(RequestSender(CODEC, KEY).secure(request, freshness))
    specifics = AutosarMessageSpecifics()
    specifics._secoc = AutosarSecOCProperties(  # what an ARXML file would say
        auth_algorithm_name="CMAC-AES-128", freshness_algorithm_name="counter",
        payload_length=2, data_id=0x30 + counter, auth_tx_bit_length=32,
        freshness_bit_length=32, freshness_tx_bit_length=8,
    )
    message = Message(frame_id=REQUEST_ID, name="SupervisorRequest", length=7, signals=[],
                      autosar_specifics=specifics)
    unsecured = bytes(ours[1:3]) + bytes(5)
    theirs = cantools_secoc.apply_authenticator(
        unsecured, message, lambda _message, data, _fv: KEY.cmac(data), freshness
    )
    assert bytes(theirs) == ours[1:]
    assert cantools_secoc.verify_authenticator(
        bytes(ours[1:]), message, lambda _message, data, _fv: KEY.cmac(data), freshness
    )
    assert ours[3] == freshness & 0xFF


def test_authenticator_data_is_data_id_payload_and_full_freshness() -> None:
    assert authenticator_data(0x31, b"\x11\x04", 0x0A0B0C0D).hex() == "003111040a0b0c0d"
    with pytest.raises(ValueError):
        authenticator_data(0x31, b"\x00\x00", MAXIMUM_FRESHNESS_VALUE + 1)


# --- forged, replayed, stale -------------------------------------------------------------------


@pytest.mark.slow
def test_forged_requests_are_never_accepted() -> None:
    rng = random.Random(6)
    verifier = RequestVerifier(CODEC, KEY)
    sender = RequestSender(CODEC, OTHER_KEY)  # a forger with the wrong key
    packer = FramePacker(CODEC)  # a forger that only knows E2E
    for _ in range(20_000):
        if rng.random() < 0.5:
            data = _data(sender.pack(True, PROPOSED))
        else:
            forged = SupervisorRequest(True, PROPOSED, freshness_value=rng.getrandbits(8),
                                       authenticator=rng.getrandbits(32))
            data = _data(packer.pack(forged))
        assert verifier.verify(data, _decode(data)) is Verdict.FORGED
    assert verifier.counts.accepted == 0 and verifier.counts.forged == 20_000
    assert verifier.latest_freshness_value == 0


def test_a_changed_bit_under_a_fresh_crc_is_forged() -> None:
    verifier = RequestVerifier(CODEC, KEY)
    sender = RequestSender(CODEC, KEY)
    genuine = _decode(_data(sender.pack(False, PROPOSED)))
    flipped = CODEC.encode(dataclasses.replace(genuine, enable_requested=True))  # CRC redone
    assert verifier.verify(flipped, _decode(flipped)) is Verdict.FORGED
    moved = CODEC.encode(dataclasses.replace(genuine, counter=genuine.counter + 1))
    assert verifier.verify(moved, _decode(moved)) is Verdict.FORGED


def test_replayed_requests_are_stale_and_never_accepted() -> None:
    verifier = RequestVerifier(CODEC, KEY)
    sender = RequestSender(CODEC, KEY)
    recorded = [_data(sender.pack(index % 2 == 0, PROPOSED)) for index in range(600)]
    for data in recorded:
        assert verifier.verify(data, _decode(data)) is Verdict.ACCEPTED
    assert verifier.latest_freshness_value == 600
    outcomes = [verifier.verify(data, _decode(data)) for data in recorded]
    assert Verdict.ACCEPTED not in outcomes
    assert outcomes[-256:] == [Verdict.STALE] * 256  # recent replays are recognised as such
    assert verifier.counts.rejected == 600 and verifier.counts.accepted == 600
    assert verifier.latest_freshness_value == 600
    fresh = _data(sender.pack(True, PROPOSED))
    assert verifier.verify(fresh, _decode(fresh)) is Verdict.ACCEPTED


def test_an_older_request_delivered_late_is_stale() -> None:
    verifier = RequestVerifier(CODEC, KEY)
    sender = RequestSender(CODEC, KEY)
    late = _data(sender.pack(True, PROPOSED))
    newer = _data(sender.pack(False, PROPOSED))
    assert verifier.verify(newer, _decode(newer)) is Verdict.ACCEPTED
    assert verifier.verify(late, _decode(late)) is Verdict.STALE


@pytest.mark.parametrize(("lost", "accepted"), [(0, True), (255, True), (1023, True),
                                                (1024, False), (5000, False)])
def test_lost_requests_are_resynchronised_within_the_window(lost: int, accepted: bool) -> None:
    verifier = RequestVerifier(CODEC, KEY)
    sender = RequestSender(CODEC, KEY)
    first = _data(sender.pack(True, PROPOSED))
    assert verifier.verify(first, _decode(first)) is Verdict.ACCEPTED
    sender.freshness_value += lost
    data = _data(sender.pack(True, PROPOSED))
    verdict = verifier.verify(data, _decode(data))
    assert (verdict is Verdict.ACCEPTED) is accepted
    assert verifier.latest_freshness_value == (2 + lost if accepted else 1)


def test_the_freshness_counter_ends_at_its_maximum() -> None:
    sender = RequestSender(CODEC, KEY, freshness_value=MAXIMUM_FRESHNESS_VALUE - 1)
    verifier = RequestVerifier(CODEC, KEY, MAXIMUM_FRESHNESS_VALUE - 1)
    data = _data(sender.pack(True, PROPOSED))
    assert verifier.verify(data, _decode(data)) is Verdict.ACCEPTED
    with pytest.raises(ValueError, match="exhausted"):
        sender.pack(True, PROPOSED)
    replay = verifier.verify(data, _decode(data))
    assert replay is not Verdict.ACCEPTED
    with pytest.raises(ValueError):
        RequestVerifier(CODEC, KEY, -1)
    with pytest.raises(ValueError):
        RequestVerifier(CODEC, KEY, verify_attempts=0)


# --- the daemon: engagement only by authentic requests, restart -------------------------------


class Daemon:
    """A core that needs a supervisor enable (auto_engage off), fed with sensor frames."""

    def __init__(self, verifier: RequestVerifier | None,
                 settings: CoreSettings | None = None) -> None:
        settings = settings or CoreSettings(
            rate_hz=500.0, state_machine=StateMachineSettings(auto_engage=False)
        )
        # its sensor frames repeat one pressure beside an open valve: what the stuck-pressure
        # check is for (tests/daemon/test_stuck_readings.py), not what this harness tests
        settings = dataclasses.replace(settings, stuck_readings=NO_STUCK_CHECK)
        self.core = DaemonCore(settings, CODEC, verifier)
        self.sensors = FramePacker(CODEC)
        self.t_s = 0.0

    def run(self, periods: int, request: bytes | None = None, every: int = 50) -> None:
        for k in range(periods):
            if request is not None and k % every == 0:
                self.core.iterate(self.t_s, Delivery(0.0, REQUEST_ID, request))
            self.core.iterate(self.t_s, self.sensors.pack(SensorFrame(0.01, 0.0, 2000.0)))
            self.t_s += 0.002


def test_only_an_authentic_fresh_request_engages_and_it_times_out() -> None:
    daemon = Daemon(RequestVerifier(CODEC, KEY))
    daemon.run(100)
    assert daemon.core.state is DaemonState.STANDBY
    assert daemon.core.fault_flags & FaultFlag.REQUEST_TIMEOUT
    forged = _data(RequestSender(CODEC, OTHER_KEY).pack(True, PROPOSED))
    daemon.run(100, forged, every=1)
    assert daemon.core.state is DaemonState.STANDBY
    assert daemon.core.counters.requests_forged == 100
    sender = RequestSender(CODEC, KEY)
    genuine = _data(sender.pack(True, PROPOSED))
    daemon.run(2, genuine)
    assert daemon.core.state is DaemonState.ACTIVE
    assert not daemon.core.fault_flags & FaultFlag.REQUEST_TIMEOUT
    daemon.run(200, genuine, every=1)  # replaying it does not keep the daemon engaged
    assert daemon.core.counters.requests_stale == 200
    assert daemon.core.state is DaemonState.STANDBY  # 0.3 s without a fresh request
    for _ in range(10):  # 10 Hz of fresh requests keep it engaged
        daemon.run(50, _data(sender.pack(True, PROPOSED)), every=50)
    assert daemon.core.state is DaemonState.ACTIVE
    daemon.run(1, _data(sender.pack(False, PROPOSED)))
    assert daemon.core.state is DaemonState.STANDBY
    assert daemon.core.counters.requests_accepted == 12


def test_an_enable_for_another_controller_selects_and_engages_it() -> None:
    """The request's controller selects the one that runs (it used to gate the enable)."""
    daemon = Daemon(RequestVerifier(CODEC, KEY))
    sender = RequestSender(CODEC, KEY)
    for _ in range(5):
        daemon.run(50, _data(sender.pack(True, ControllerSelection.CFC)), every=50)
    assert daemon.core.state is DaemonState.ACTIVE
    assert daemon.core.selection is ControllerSelection.CFC
    assert daemon.core.controller.name == "cfc"
    assert daemon.core.counters.requests_accepted == 5
    assert daemon.core.counters.controller_switches == 1


def test_an_enable_for_a_controller_that_may_not_run_changes_nothing() -> None:
    settings = CoreSettings(rate_hz=500.0, state_machine=StateMachineSettings(auto_engage=False),
                            switchable_controllers=("proposed", "cfc"))
    daemon = Daemon(RequestVerifier(CODEC, KEY), settings)
    sender = RequestSender(CODEC, KEY)
    for _ in range(5):
        daemon.run(50, _data(sender.pack(True, ControllerSelection.LQR)), every=50)
    assert daemon.core.state is DaemonState.STANDBY
    assert daemon.core.selection is ControllerSelection.PROPOSED
    assert daemon.core.counters.requests_accepted == 0
    assert daemon.core.counters.requests_unknown_controller == 5
    diagnostics = daemon.core.authentication_diagnostics()
    assert diagnostics.request_unknown_controller_count == 5
    assert ControllerSelection.LQR not in daemon.core.controllers  # never built


def test_without_a_key_every_request_is_rejected() -> None:
    daemon = Daemon(None)
    daemon.run(200, _data(RequestSender(CODEC, KEY).pack(True, PROPOSED)), every=1)
    assert daemon.core.state is DaemonState.STANDBY
    assert daemon.core.counters.requests_unauthenticated == 200


def test_bad_request_frames_are_counted_in_the_receive_diagnostics() -> None:
    daemon = Daemon(RequestVerifier(CODEC, KEY))
    good = bytearray(_data(RequestSender(CODEC, KEY).pack(True, PROPOSED)))
    good[5] ^= 1  # CRC no longer matches
    daemon.core.on_frame(0.0, REQUEST_ID, bytes(good))
    daemon.core.on_frame(0.0, REQUEST_ID, bytes(good[:5]))
    diagnostics = daemon.core.status_frames()[2]
    assert diagnostics.crc_failure_count == 1 and diagnostics.length_failure_count == 1


@pytest.mark.slow
def test_a_valid_request_after_a_daemon_restart_is_accepted(tmp_path: Path) -> None:
    """The documented resynchronisation: the stored freshness survives, replays stay stale."""
    store_path = tmp_path / "freshness.json"
    sender = RequestSender(CODEC, KEY)
    first = Daemon(RequestVerifier(CODEC, KEY, FreshnessStore(store_path, KEY.key_id).load()))
    recorded = []
    for _ in range(30):
        data = _data(sender.pack(True, PROPOSED))
        recorded.append(data)
        first.run(50, data)
        assert first.core.verifier is not None
        FreshnessStore(store_path, KEY.key_id).save(first.core.verifier.latest_freshness_value)
    assert first.core.state is DaemonState.ACTIVE
    for _ in range(40):  # the supervisor keeps sending while the daemon restarts (4 s)
        sender.pack(True, PROPOSED)
    second = Daemon(RequestVerifier(CODEC, KEY, FreshnessStore(store_path, KEY.key_id).load()))
    for data in recorded:
        second.run(1, data)
    assert second.core.counters.requests_accepted == 0
    assert second.core.counters.requests_stale == 30
    second.run(100, _data(sender.pack(True, PROPOSED)), every=100)
    second.run(50, _data(sender.pack(True, PROPOSED)))
    assert second.core.counters.requests_accepted == 2
    assert second.core.state is DaemonState.ACTIVE


def test_without_the_stored_freshness_the_old_requests_would_replay(tmp_path: Path) -> None:
    """Why the store exists: a verifier starting from 0 accepts recorded requests."""
    sender = RequestSender(CODEC, KEY)
    recorded = _data(sender.pack(True, PROPOSED))
    forgetful = RequestVerifier(CODEC, KEY)
    assert forgetful.verify(recorded, _decode(recorded)) is Verdict.ACCEPTED


# --- key file and freshness file --------------------------------------------------------------


def _key_file(tmp_path: Path, content: bytes, mode: int) -> Path:
    path = tmp_path / "request.key"
    path.write_bytes(content)
    path.chmod(mode)
    return path


@pytest.mark.parametrize("content", [b"2b7e151628aed2a6abf7158809cf4f3c\n",
                                     b"  2B7E151628AED2A6ABF7158809CF4F3C  ",
                                     bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")])
@pytest.mark.parametrize("mode", [0o600, 0o400, 0o700])
def test_a_private_key_file_loads(tmp_path: Path, content: bytes, mode: int) -> None:
    assert load_key(_key_file(tmp_path, content, mode)).key_id == KEY.key_id


@pytest.mark.parametrize(("mode", "message"), [
    (0o644, "accessible to its group or to other users (mode 0644); run chmod 600"),
    (0o640, "accessible to its group or to other users (mode 0640); run chmod 600"),
    (0o604, "(mode 0604)"),
    (0o602, "(mode 0602)"),
    (0o601, "(mode 0601)"),
    (0o660, "(mode 0660)"),
    (0o620, "(mode 0620)"),
    (0o610, "(mode 0610)"),
])
def test_a_key_file_others_can_reach_is_refused(tmp_path: Path, mode: int, message: str) -> None:
    """Any group or other permission bit refuses the key (README: not readable by others)."""
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_key(_key_file(tmp_path, b"00" * 16, mode))


@pytest.mark.parametrize("content", [b"", b"00" * 15, b"zz" * 16, bytes(17), b"00" * 17])
def test_a_malformed_key_file_is_refused(tmp_path: Path, content: bytes) -> None:
    with pytest.raises(ConfigError, match="32 hex digits or 16 raw bytes"):
        load_key(_key_file(tmp_path, content, 0o600))


def test_a_missing_key_or_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such key file"):
        load_key(tmp_path / "absent.key")
    directory = tmp_path / "dir.key"
    directory.mkdir(mode=0o700)
    with pytest.raises(ConfigError, match="regular file"):
        load_key(directory)


def test_the_freshness_store_round_trips_and_belongs_to_its_key(tmp_path: Path) -> None:
    path = tmp_path / "state" / "freshness.json"
    path.parent.mkdir()
    store = FreshnessStore(path, KEY.key_id)
    assert store.load() == 0
    store.save(41)
    store.save(42)
    assert FreshnessStore(path, KEY.key_id).load() == 42
    assert path.stat().st_mode & 0o077 == 0
    assert FreshnessStore(path, OTHER_KEY.key_id).load() == 0  # a new key starts again
    assert os.listdir(path.parent) == ["freshness.json"]


@pytest.mark.parametrize("content", ["", "{", '{"key_id": 1}', "[]",
                                     '{"key_id": "%s", "freshness_value": -1}',
                                     '{"key_id": "%s", "freshness_value": "7"}'])
def test_an_unreadable_freshness_file_stops_the_start(tmp_path: Path, content: str) -> None:
    path = tmp_path / "freshness.json"
    path.write_text(content.replace("%s", KEY.key_id) if "%s" in content else content)
    with pytest.raises(ConfigError, match=r"security\.freshness_path"):
        FreshnessStore(path, KEY.key_id).load()


def test_security_configuration(tmp_path: Path) -> None:
    config = daemon_config_from_mapping(
        {"security": {"key_path": "k.key", "freshness_path": "f.json", "verify_attempts": 8}},
        base=tmp_path,
    )
    assert config.security == SecuritySettings(tmp_path / "k.key", tmp_path / "f.json", 8)
    assert daemon_config_from_mapping({}).security == SecuritySettings()
    for table, field in (({"key_path": "k.key"}, "security.freshness_path"),
                         ({"key_path": "k", "freshness_path": "k"}, "security.freshness_path"),
                         ({"verify_attempts": 0}, "security.verify_attempts"),
                         ({"key": "k"}, "security.key")):
        with pytest.raises(ConfigError, match=re.escape(field)):
            daemon_config_from_mapping({"security": table}, base=tmp_path)


def test_open_request_verifier_loads_key_and_freshness(tmp_path: Path) -> None:
    key_path = _key_file(tmp_path, b"2b7e151628aed2a6abf7158809cf4f3c", 0o600)
    FreshnessStore(tmp_path / "f.json", KEY.key_id).save(77)
    settings = SecuritySettings(key_path, tmp_path / "f.json", 4)
    verifier, store = open_request_verifier(settings, CODEC)
    assert verifier is not None and store is not None
    assert verifier.latest_freshness_value == 77 and verifier.key_id == KEY.key_id
    assert open_request_verifier(SecuritySettings(), CODEC) == (None, None)


def test_the_daemon_refuses_to_start_with_a_world_readable_key(tmp_path: Path) -> None:
    key_path = _key_file(tmp_path, b"00" * 16, 0o644)
    config = daemon_config_from_mapping(
        {"bus": {"interface": "virtual"},
         "security": {"key_path": str(key_path), "freshness_path": "f.json"}},
        source="daemon.toml", base=tmp_path,
    )
    with pytest.raises(ConfigError, match="accessible to its group or to other users"):
        run_daemon(config, duration_s=0.1)


@pytest.mark.slow
def test_run_prints_one_line_and_exits_2_for_a_world_readable_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _key_file(tmp_path, b"00" * 16, 0o644)
    config = tmp_path / "daemon.toml"
    config.write_text('[bus]\ninterface = "virtual"\n[security]\nkey_path = "request.key"\n'
                      'freshness_path = "freshness.json"\n')
    result = run_in_process(capsys, "run", "--config", str(config), "--duration-s", "1")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "security.key_path" in lines[0] and "mode 0644" in lines[0]
