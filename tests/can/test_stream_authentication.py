"""Authenticated sensor and command streams (secoc): layout, freshness, replay, restart, store."""

from __future__ import annotations

import dataclasses
import itertools
import json
import random
from pathlib import Path

import pytest
from cantools.autosar import secoc as cantools_secoc
from cantools.database.can import Message
from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics
from cantools.database.can.formats.arxml.secoc_properties import AutosarSecOCProperties

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    CommandAuthenticationFrame,
    ControllerSelection,
    DaemonState,
    SensorAuthenticationFrame,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.can.freshness_store import StreamFreshnessStore
from pneusus_hil.can.secoc import (
    FRESHNESS_TICKS_PER_S,
    STREAM_CANDIDATES,
    SecOcKey,
    StreamSender,
    StreamVerifier,
    authenticator_data,
    stream_secured_bytes,
)
from pneusus_hil.errors import ConfigError

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c"))
OTHER_KEY = SecOcKey(bytes(16))
EPOCH_S = 1_750_000_000.0
PERIOD_S = 0.002


class Clock:
    """A wall clock the test moves (s since 1970)."""

    def __init__(self, t_s: float = EPOCH_S) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s


def sensor_data(packer: FramePacker, k: int) -> bytes:
    return bytes(packer.pack(SensorFrame(1e-5 * (k % 300), -2e-5 * (k % 7), 10.0 * k % 5000)).data)


def genuine_stream(count: int, clock: Clock, sender: StreamSender | None = None,
                   ) -> list[tuple[bytes, SensorAuthenticationFrame]]:
    """``count`` (data, authentication) pairs, one per 2 ms of ``clock``."""
    packer = FramePacker(CODEC)
    sender = sender or StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    pairs = []
    for k in range(count):
        data = sensor_data(packer, k)
        authentication = sender.authenticate(data)
        assert isinstance(authentication, SensorAuthenticationFrame)
        pairs.append((data, authentication))
        clock.t_s += PERIOD_S
    return pairs


def deliver(verifier: StreamVerifier, data: bytes, authentication) -> bytes | None:
    verifier.on_data(data)
    return verifier.verify(authentication.freshness_value, authentication.authenticator)


# --- layout ----------------------------------------------------------------------------------


def test_the_mac_is_cantools_secoc_over_data_id_secured_bytes_and_64_bit_freshness() -> None:
    clock = Clock()
    sender = StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    data = sensor_data(FramePacker(CODEC), 5)
    authentication = sender.authenticate(data)
    freshness = sender.freshness_value
    specifics = AutosarMessageSpecifics()
    specifics._secoc = AutosarSecOCProperties(  # what an ARXML file would say
        auth_algorithm_name="CMAC-AES-128", freshness_algorithm_name="counter",
        payload_length=7, data_id=0x100, auth_tx_bit_length=32,
        freshness_bit_length=64, freshness_tx_bit_length=32,
    )
    message = Message(frame_id=0x100, name="CornerSensor", length=15, signals=[],
                      autosar_specifics=specifics)
    theirs = cantools_secoc.compute_authenticator(
        stream_secured_bytes(data) + bytes(8), message,
        lambda _message, payload, _fv: KEY.cmac(payload), freshness)
    assert theirs[:4] == authentication.authenticator.to_bytes(4, "little")
    wire = CODEC.encode(authentication)
    assert wire[:4] == (freshness & 0xFFFFFFFF).to_bytes(4, "little")  # FV LSBs, Intel
    assert wire[4:] == theirs[:4]  # the first CMAC bytes, in order
    assert authenticator_data(0x100, bytes(7), 1, 64).hex() == "0100" + "00" * 14 + "01"


def test_the_e2e_counter_and_crc_are_not_covered_but_every_value_bit_is() -> None:
    packer = FramePacker(CODEC)
    first = bytes(packer.pack(SensorFrame(0.001, 0.0, 100.0)).data)
    second = bytes(packer.pack(SensorFrame(0.001, 0.0, 100.0)).data)  # next counter, new CRC
    assert first != second and stream_secured_bytes(first) == stream_secured_bytes(second)
    for bit in range(12, 64):  # reserved bits 12..15 and every value bit
        changed = bytearray(first)
        changed[bit // 8] ^= 1 << (bit % 8)
        assert stream_secured_bytes(changed) != stream_secured_bytes(first), bit


def test_the_streams_have_their_own_data_ids_and_frames() -> None:
    sensor = StreamSender.for_frame(CODEC, SensorFrame, KEY, Clock())
    command = StreamSender.for_frame(CODEC, ValveCommandFrame, KEY, Clock())
    assert (sensor.data_id, command.data_id) == (0x100, 0x110)
    data = bytes(FramePacker(CODEC).pack(
        ValveCommandFrame(1.0, ControllerSelection.PROPOSED, DaemonState.ACTIVE)).data)
    assert isinstance(command.authenticate(data), CommandAuthenticationFrame)
    # A sensor MAC never verifies on the command stream (another Data ID), same bytes, same FV.
    clock = Clock()
    pairs = genuine_stream(1, clock)
    commands = StreamVerifier.for_frame(CODEC, ValveCommandFrame, KEY, wall_clock=clock)
    assert deliver(commands, *pairs[0]) is None and commands.counts.forged == 1


# --- the sender's freshness --------------------------------------------------------------------


def test_freshness_is_monotonic_per_frame_and_never_below_the_wall_clock() -> None:
    clock = Clock()
    sender = StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    data = sensor_data(FramePacker(CODEC), 0)
    values = []
    for step_s in [0.002] * 5 + [0.0] * 5 + [-3.0] + [0.002] * 3:  # a burst, a clock step back
        clock.t_s += step_s
        sender.authenticate(data)
        values.append(sender.freshness_value)
        assert sender.freshness_value >= int(clock.t_s * FRESHNESS_TICKS_PER_S)
    assert all(b > a for a, b in itertools.pairwise(values))


def test_a_restarted_sender_continues_above_every_value_it_used() -> None:
    clock = Clock()
    first = StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    data = sensor_data(FramePacker(CODEC), 0)
    for _ in range(1000):  # a lock-step run at 4 kHz, faster than real time
        first.authenticate(data)
        clock.t_s += 0.00025
    clock.t_s += 0.5  # the restart takes half a second; nothing was stored
    second = StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    second.authenticate(data)
    assert second.freshness_value > first.freshness_value


# --- the receiver --------------------------------------------------------------------------------


def test_a_genuine_stream_is_accepted_frame_by_frame() -> None:
    clock = Clock()
    pairs = genuine_stream(500, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    assert [deliver(verifier, *pair) for pair in pairs] == [data for data, _ in pairs]
    assert verifier.counts.accepted == 500 and verifier.counts.forged == 0


def test_replayed_frames_are_stale_and_never_accepted() -> None:
    clock = Clock()
    pairs = genuine_stream(300, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    for pair in pairs:
        assert deliver(verifier, *pair) is not None
    rng = random.Random(1)
    for _ in range(600):
        assert deliver(verifier, *rng.choice(pairs)) is None
    assert verifier.counts.stale == 600 and verifier.counts.accepted == 300


def test_a_frame_delivered_late_is_stale() -> None:
    clock = Clock()
    pairs = genuine_stream(3, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    assert deliver(verifier, *pairs[0]) is not None
    assert deliver(verifier, *pairs[2]) is not None
    assert deliver(verifier, *pairs[1]) is None and verifier.counts.stale == 1


def test_forged_and_altered_frames_are_rejected() -> None:
    clock = Clock()
    pairs = genuine_stream(200, clock)
    forger = genuine_stream(200, Clock(), StreamSender.for_frame(CODEC, SensorFrame, OTHER_KEY,
                                                                 Clock()))
    verifiers = [StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
                 for _ in range(3)]
    rng = random.Random(2)
    for (data, authentication), (_, forged) in zip(pairs, forger, strict=True):
        assert deliver(verifiers[0], data, forged) is None  # the wrong key
        altered = bytearray(data)
        altered[2 + rng.randrange(6)] ^= 1 << rng.randrange(8)
        assert deliver(verifiers[1], bytes(altered), authentication) is None  # a changed value
        random_mac = dataclasses.replace(authentication, authenticator=rng.getrandbits(32))
        assert deliver(verifiers[2], data, random_mac) is None
    for verifier in verifiers:
        assert verifier.counts.accepted == 0 and verifier.counts.forged == 200


def test_lost_frames_and_long_outages_resynchronise_at_the_next_frame() -> None:
    clock = Clock()
    pairs = genuine_stream(1000, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    for index in (0, 1, 5, 900):  # 3 and 894 frames lost
        assert deliver(verifier, *pairs[index]) == pairs[index][0]
    clock.t_s += 30 * 86400.0  # the receiver was away for 30 days; the sender ran on
    later = genuine_stream(1, clock, StreamSender.for_frame(CODEC, SensorFrame, KEY, clock))
    assert deliver(verifier, *later[0]) is not None
    assert verifier.counts.accepted == 5


def test_a_sender_clock_far_behind_the_receivers_is_rejected_not_accepted() -> None:
    """The documented limit: the window's lower edge is 72.8 h below the receiver's clock."""
    sender_clock = Clock()
    pairs = genuine_stream(2, sender_clock)
    receiver_clock = Clock(EPOCH_S + 73 * 3600.0)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=receiver_clock)
    assert deliver(verifier, *pairs[0]) is None
    receiver_clock.t_s = EPOCH_S + 72 * 3600.0
    assert deliver(verifier, *pairs[1]) is not None


def test_injected_data_frames_between_data_and_mac_do_not_block_the_genuine_one() -> None:
    clock = Clock()
    pairs = genuine_stream(50, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    rng = random.Random(3)
    for data, authentication in pairs:
        verifier.on_data(data)
        for _ in range(STREAM_CANDIDATES - 1):
            verifier.on_data(rng.randbytes(8))
        assert verifier.verify(authentication.freshness_value,
                               authentication.authenticator) == data
    # Each injected frame is pushed out by the next ones, unchecked; the last few still wait.
    assert verifier.counts.unauthenticated_data == 49 * (STREAM_CANDIDATES - 1)
    # One more injected frame than the buffer holds pushes the genuine one out: that period is
    # lost (the daemon bridges it), nothing false is accepted.
    data, authentication = genuine_stream(1, clock)[0]
    verifier.on_data(data)
    for _ in range(STREAM_CANDIDATES):
        verifier.on_data(rng.randbytes(8))
    assert verifier.verify(authentication.freshness_value, authentication.authenticator) is None


def test_a_mac_frame_before_its_data_frame_is_rejected() -> None:
    clock = Clock()
    (data, authentication), = genuine_stream(1, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    assert verifier.verify(authentication.freshness_value, authentication.authenticator) is None
    verifier.on_data(data)
    assert verifier.counts.forged == 1 and verifier.counts.accepted == 0


# --- restart of the receiver ---------------------------------------------------------------------


class MemoryStore:
    """A store that records every write (the file store is tested below)."""

    def __init__(self, fail: bool = False) -> None:
        self.values: list[int] = []
        self.fail = fail

    def save(self, value: int) -> bool:
        if self.fail:
            return False
        self.values.append(value)
        return True


def test_the_lease_is_written_before_a_value_beyond_it_is_accepted_once_a_second() -> None:
    clock = Clock()
    pairs = genuine_stream(5000, clock)  # 10 s at 500 Hz
    store = MemoryStore()
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock,
                                        persist=store.save)
    for data, authentication in pairs:
        assert deliver(verifier, data, authentication) is not None
        assert verifier.latest_freshness_value <= store.values[-1]  # never beyond the lease
    assert 10 <= len(store.values) <= 11


def test_after_a_restart_no_frame_accepted_before_it_is_accepted_again() -> None:
    clock = Clock()
    pairs = genuine_stream(1500, clock)
    store = MemoryStore()
    first = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock, persist=store.save)
    for pair in pairs:
        assert deliver(first, *pair) is not None
    # The daemon crashes right after the last frame; it restarts from the stored lease.
    second = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock,
                                      persist=store.save, latest_freshness_value=store.values[-1])
    assert all(deliver(second, *pair) is None for pair in pairs)
    assert second.counts.accepted == 0 and second.counts.stale == len(pairs)
    clock.t_s += 1.5  # the restart took 1.5 s: the sender's next frame is accepted at once
    sender = StreamSender.for_frame(CODEC, SensorFrame, KEY, clock)
    assert deliver(second, *genuine_stream(1, clock, sender)[0]) is not None


def test_without_the_stored_lease_the_old_frames_would_replay() -> None:
    """Why the store exists: a receiver that starts from 0 accepts a recorded frame."""
    clock = Clock()
    pairs = genuine_stream(10, clock)
    fresh = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock)
    assert deliver(fresh, *pairs[0]) is not None


def test_a_frame_whose_lease_cannot_be_stored_is_rejected() -> None:
    clock = Clock()
    pairs = genuine_stream(2, clock)
    verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=clock,
                                        persist=MemoryStore(fail=True).save)
    assert deliver(verifier, *pairs[0]) is None and verifier.counts.unpersisted == 1
    assert verifier.latest_freshness_value == 0


def test_the_file_store_round_trips_and_belongs_to_its_key_and_stream(tmp_path: Path) -> None:
    path = tmp_path / "sensor.json"
    store = StreamFreshnessStore(path, KEY.key_id, "CornerSensor")
    assert store.load() == 0
    assert store.save(2**60 + 5)
    assert StreamFreshnessStore(path, KEY.key_id, "CornerSensor").load() == 2**60 + 5
    assert (path.stat().st_mode & 0o777) == 0o600
    assert StreamFreshnessStore(path, OTHER_KEY.key_id, "CornerSensor").load() == 0
    with pytest.raises(ConfigError, match="give every stream its own file"):
        StreamFreshnessStore(path, KEY.key_id, "ValveCommand").load()
    path.write_text("{not json")
    with pytest.raises(ConfigError, match=r"frame_freshness_path.*not a stream freshness file"):
        StreamFreshnessStore(path, KEY.key_id, "CornerSensor").load()
    path.write_text(json.dumps({"key_id": KEY.key_id, "stream": "CornerSensor",
                                "freshness_value": -1}))
    with pytest.raises(ConfigError, match=r"is not 0\.\.2"):
        StreamFreshnessStore(path, KEY.key_id, "CornerSensor").load()


def test_the_file_store_reports_a_failed_write(tmp_path: Path) -> None:
    store = StreamFreshnessStore(tmp_path / "missing" / "sensor.json", KEY.key_id, "CornerSensor")
    assert not store.save(7) and store.failed_writes == 1


def test_verifier_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="candidates"):
        StreamVerifier(KEY, 0x100, candidates=0)
    with pytest.raises(ValueError, match="freshness value"):
        StreamVerifier(KEY, 0x100, latest_freshness_value=-1)
    with pytest.raises(ValueError, match="8 bytes"):
        stream_secured_bytes(b"1234567")
