"""Fuzzing the daemon's receive path and the codec with random frames on every identifier.

100,000 frames in all (a seeded generator for most, hypothesis for the rest): random
identifiers (every DBC identifier and any other 11-bit one), random lengths and payloads, and
frames with a correct E2E CRC around random bytes or random in-range values, so that every
check is reached. Properties: nothing raises; every frame the core sends encodes strictly (so
no command is out of range or non-finite); every received frame is counted exactly once.
"""

from __future__ import annotations

import dataclasses
import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant_emulator.faults import Delivery
from pneusus_hil.can.codec import Codec, CodecError, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    CornerLayoutFrame,
    ReceiveDiagnosticsFrame,
    SensorFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.can.secoc import RequestSender, RequestVerifier, SecOcKey
from pneusus_hil.daemon.core import CoreSettings, DaemonCore

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes(range(16)))
SENSOR = CODEC.spec(SensorFrame)
REQUEST = CODEC.spec(SupervisorRequest)
DBC_IDS = [spec.arbitration_id for spec in CODEC.specs]
SEEDED_FRAMES = 90_000
HYPOTHESIS_EXAMPLES = 250
FRAMES_PER_EXAMPLE = 40  # 250 * 40 = 10,000 more


class Harness:
    """A daemon core (with a verifier) fed frames and ticks; checks what it sends."""

    def __init__(self) -> None:
        self.core = DaemonCore(CoreSettings(rate_hz=500.0), CODEC, RequestVerifier(CODEC, KEY))
        self.t_s = 0.0
        self.fed = 0
        self.sent_commands = 0

    def feed(self, arbitration_id: int, data: bytes, advance_s: float) -> None:
        self.t_s += advance_s
        out = self.core.iterate(self.t_s, Delivery(0.0, arbitration_id, data))
        self.fed += 1
        for frame in out:
            CODEC.encode(frame)  # strict: raises for any out-of-range or non-finite value
            if isinstance(frame, ValveCommandFrame):
                self.sent_commands += 1
                assert math.isfinite(frame.valve_voltage_v)
                assert abs(frame.valve_voltage_v) <= 10.0

    def counted(self) -> int:
        """Every way a received frame can be counted, summed."""
        monitor = self.core.monitor.counts()
        requests = self.core.request_receive_counts
        counters = self.core.counters
        return (monitor.accepted + monitor.failures + monitor.unknown_id + monitor.ignored
                + requests.length + requests.crc + requests.out_of_range
                + counters.requests_accepted + counters.requests_forged
                + counters.requests_stale + counters.requests_unauthenticated)


def random_frame(rng: random.Random, packer: FramePacker, sender: RequestSender,
                 replays: list[bytes]) -> tuple[int, bytes]:
    """One frame of a random kind (see the module docstring); ``replays`` collects authentic
    requests an attacker recorded."""
    kind = rng.random()
    arbitration_id = rng.choice(DBC_IDS) if rng.random() < 0.7 else rng.randrange(0x800)
    if kind < 0.3:  # anything
        return arbitration_id, rng.randbytes(rng.randrange(9))
    if kind < 0.5:  # a correct CRC around random bytes, on a protected identifier
        # (not the corner's wire-layout frame: a valid one with another fingerprint keeps the
        # daemon from engaging at all, by design, tested in tests/can/test_wire_layout.py)
        spec = rng.choice([spec for spec in CODEC.specs if spec.e2e is not None
                           and spec.frame_type is not CornerLayoutFrame])
        return spec.arbitration_id, spec.e2e.protect(rng.randbytes(8), rng.randrange(16))
    if kind < 0.9:  # a valid sensor frame with random in-range values, sometimes replayed
        frame = SensorFrame(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2),
                            rng.uniform(-204000.0, 1.368e6))
        if rng.random() < 0.6:
            frame = SensorFrame(rng.gauss(0.0, 0.005), rng.gauss(0.0, 0.005),
                                rng.gauss(0.0, 5e3))
        message = packer.pack(frame)
        return message.arbitration_id, bytes(message.data)
    if kind < 0.95:  # an authentic request, a replayed one, or a tampered one with a fresh CRC
        if replays and rng.random() < 0.3:
            return REQUEST.arbitration_id, rng.choice(replays)
        message = sender.pack(rng.random() < 0.5, ControllerSelection.PROPOSED)
        data = bytes(message.data)
        if len(replays) < 100:
            replays.append(data)
        if rng.random() < 0.5:
            request = CODEC.decode(REQUEST.arbitration_id, data)
            data = CODEC.encode(dataclasses.replace(request, authenticator=rng.getrandbits(32)))
        return REQUEST.arbitration_id, data
    return SENSOR.arbitration_id, rng.randbytes(rng.choice((0, 1, 7, 8, 8, 8)))


def stream(rng: random.Random):
    """Calm stretches (sensor frames every 2 ms, values on a random walk, some garbage between
    them) so that the daemon engages and its controller runs on random inputs, and stormy
    stretches of random frames at random times."""
    packer = FramePacker(CODEC)
    sender = RequestSender(CODEC, KEY)
    replays: list[bytes] = []
    body_m, pressure_pa = 0.0, 0.0
    while True:
        calm = rng.random() < 0.7
        for _ in range(rng.randrange(50, 400)):
            if calm and rng.random() < 0.9:
                body_m = min(max(body_m + rng.gauss(0.0, 0.0005), -0.19), 0.19)
                pressure_pa = min(max(pressure_pa + rng.gauss(0.0, 2e3), -1.9e5), 3.9e5)
                if rng.random() < 0.01:
                    body_m = rng.uniform(-0.2, 0.2)
                frame = SensorFrame(body_m, rng.gauss(0.0, 0.002), pressure_pa)
                yield SENSOR.arbitration_id, bytes(packer.pack(frame).data), 0.002
            else:
                arbitration_id, data = random_frame(rng, packer, sender, replays)
                advance_s = 0.0 if calm else rng.choice((0.0, 0.0005, 0.002, 0.01))
                yield arbitration_id, data, advance_s


@pytest.mark.slow
def test_ninety_thousand_seeded_random_frames_into_the_receive_path() -> None:
    rng = random.Random(2024)
    harness = Harness()
    frames = stream(rng)
    for _ in range(SEEDED_FRAMES):
        harness.feed(*next(frames))
    assert harness.counted() == harness.fed == SEEDED_FRAMES
    assert harness.core.counters.control_steps > 10_000  # the controller ran on random inputs
    assert harness.core.counters.engagements > 10
    assert harness.core.state_machine.safe_entries > 10
    counts = harness.core.monitor.counts()
    assert min(counts.accepted, counts.crc, counts.length, counts.repeated,
               counts.out_of_range, counts.unknown_id, counts.ignored) > 0
    assert harness.core.counters.requests_accepted > 0
    assert harness.core.counters.requests_forged > 0
    assert harness.core.counters.requests_stale > 0
    assert harness.sent_commands > 0
    # The diagnostics frames go out every 100 ms, every fifth status round at 500 Hz.
    rounds = (harness.core.status_frames() for _ in range(5))
    diagnostics = next(frame for frames in rounds for frame in frames
                       if isinstance(frame, ReceiveDiagnosticsFrame))
    assert diagnostics.crc_failure_count == 255  # saturated, not wrapped


frames = st.tuples(
    st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF)),
    st.binary(min_size=0, max_size=8),
    st.sampled_from((0.0, 0.0005, 0.002, 0.05)),
)


@pytest.mark.slow
@settings(max_examples=HYPOTHESIS_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames, min_size=FRAMES_PER_EXAMPLE, max_size=FRAMES_PER_EXAMPLE),
       st.booleans())
def test_hypothesis_frames_are_all_counted_and_never_crash(
    sequence: list[tuple[int, bytes, float]], fix_crc: bool
) -> None:
    harness = Harness()
    for arbitration_id, data, advance_s in sequence:
        spec = CODEC.spec_for_id(arbitration_id)
        if fix_crc and spec is not None and spec.e2e is not None and len(data) >= 2:
            data = spec.e2e.protect(data, data[1] & 0x0F)
        harness.feed(arbitration_id, data, advance_s)
    assert harness.counted() == harness.fed


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF)),
       st.binary(min_size=0, max_size=64), st.booleans(), st.booleans())
def test_the_codec_decodes_or_raises_a_codec_error(
    arbitration_id: int, data: bytes, extended: bool, fix_crc: bool
) -> None:
    spec = CODEC.spec_for_id(arbitration_id)
    if fix_crc and spec is not None and spec.e2e is not None and len(data) >= 2:
        data = spec.e2e.protect(data, data[1] & 0x0F)
    try:
        frame = CODEC.decode(arbitration_id, data, is_extended_id=extended)
    except CodecError as error:
        assert error.kind in ("unknown_id", "length", "crc", "out_of_range")
        return
    assert not extended and spec is not None and len(data) == spec.length_bytes
    encoded = CODEC.encode(frame)  # what decodes, encodes strictly again
    assert CODEC.decode(arbitration_id, encoded) == frame
