"""The codec's per-period fast paths equal its reference paths and cantools' own results.

The fast paths (:class:`pneusus_hil.can.fast_path._Plan`, the table-driven E2E CRC) are derived
from the cantools message definitions and crccheck's CRC class; here every result they give
is compared with the full path (strict cantools encode, every check by name) on random frames
and random payloads, and every refusal is checked to be the full path's error.
"""

from __future__ import annotations

import random

import pytest
from cantools.autosar import end_to_end
from hypothesis import given, settings
from hypothesis import strategies as st

from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec, CodecError, FramePacker, SignalRangeError
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    FaultFlag,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from tests.can.test_codec_properties import FRAMES

CODEC = Codec.from_dbc()
EXAMPLES = settings(max_examples=300, deadline=None)


def test_table_crc_equals_cantools_for_every_data_id() -> None:
    generator = random.Random(12)
    for data_id in range(256):
        for length in (2, 3, 8):
            payload = bytes(generator.randrange(256) for _ in range(length))
            assert e2e.profile2_crc(payload, data_id) == end_to_end.compute_profile2_crc(
                payload, data_id)


@EXAMPLES
@given(FRAMES)
def test_fast_encode_equals_the_strict_reference_path(frame: object) -> None:
    counter = getattr(frame, "counter", None) if CODEC.spec(type(frame)).e2e else None
    assert CODEC.encode(frame) == CODEC._encode_checked(frame, counter)  # type: ignore[arg-type]


@EXAMPLES
@given(FRAMES)
def test_fast_decode_equals_the_reference_path(frame: object) -> None:
    spec = CODEC.spec(type(frame))
    wire = CODEC.encode(frame)  # type: ignore[arg-type]
    fast = CODEC.decode_intact(spec, wire)
    assert fast == CODEC._decode_fields(spec, wire, False)
    assert type(fast.__dict__.get("counter", 0)) is int


@settings(max_examples=500, deadline=None)
@given(st.binary(min_size=8, max_size=8), st.sampled_from(
    [SensorFrame, ValveCommandFrame, StatusFrame, SupervisorRequest]))
def test_random_intact_payloads_decode_or_fail_as_the_reference(payload: bytes,
                                                                 frame_type: type) -> None:
    spec = CODEC.spec(frame_type)
    if spec.e2e is not None:  # make the CRC right: only the ranges and fields are left
        payload = spec.e2e.protect(payload, payload[1] & 0x0F)
    try:
        expected: object = CODEC._decode_fields(spec, payload, False)
    except CodecError as error:
        expected = (type(error), str(error))
    try:
        actual: object = CODEC.decode_intact(spec, payload)
    except CodecError as error:
        actual = (type(error), str(error))
    assert actual == expected


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 10.5, True, "1", None])
def test_refused_values_raise_the_reference_error(value: object) -> None:
    frame = ValveCommandFrame(value, ControllerSelection.PROPOSED, DaemonState.ACTIVE)  # type: ignore[arg-type]
    with pytest.raises(SignalRangeError) as fast:
        CODEC.encode(frame)
    with pytest.raises(SignalRangeError) as reference:
        CODEC._encode_checked(frame, 0)
    assert str(fast.value) == str(reference.value)


def test_a_whole_float_on_an_integer_signal_takes_the_reference_path() -> None:
    frame = StatusFrame(DaemonState.ACTIVE, FaultFlag.NONE, 0.0, 0.01, 3.0)  # type: ignore[arg-type]
    assert CODEC.encode(frame) == CODEC._encode_checked(frame, 0)
    with pytest.raises(SignalRangeError, match="must be an integer"):
        CODEC.encode(StatusFrame(DaemonState.ACTIVE, FaultFlag.NONE, 0.0, 0.01, 3.5))  # type: ignore[arg-type]


def test_packer_numbers_without_copying_and_equals_the_old_packing() -> None:
    packer = FramePacker(CODEC)
    frame = ValveCommandFrame(1.25, ControllerSelection.PROPOSED_ROAD, DaemonState.ACTIVE, 7,
                              counter=9)
    for expected_counter in (*range(1, 16), 0, 1):
        message = packer.pack(frame)
        assert message.data[1] & 0x0F == expected_counter
        assert bytes(message.data) == CODEC._encode_checked(frame, expected_counter)
    assert frame.counter == 9  # the frame itself is not renumbered


def test_every_message_of_the_shipped_dbc_has_the_fast_paths() -> None:
    # The bit layout covers every signal (Intel byte order, integer raw values): no message
    # of the shipped DBC silently falls back to the full path in every period.
    assert all(plan.fast for plan in CODEC._plans.values())
    frame = ValveCommandFrame(-3.25, ControllerSelection.LQR, DaemonState.SAFE, 12)
    assert CODEC._plans[ValveCommandFrame].fast_payload(frame, 5) is not None
