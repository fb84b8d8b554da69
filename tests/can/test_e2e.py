"""E2E Profile 2: the published CRC-8H2F and Profile 2 vectors, counters, configuration."""

from __future__ import annotations

import pytest

from pneusus_hil.can import e2e

# AUTOSAR CRC library (SWS_Crc) vectors for CRC-8H2F, and the catalogue check value.
CRC8_H2F_VECTORS = [
    ("00000000", 0x12),
    ("F20183", 0xC2),
    ("0FAA0055", 0xC6),
    ("00FF5511", 0x77),
    ("332255AABBCCDDEEFF", 0x11),
    ("926B55", 0x33),
    ("FFFFFFFF", 0x6C),
]


@pytest.mark.parametrize(("data_hex", "expected"), CRC8_H2F_VECTORS)
def test_crc8_h2f_matches_the_autosar_crc_library_vectors(data_hex: str, expected: int) -> None:
    assert e2e.crc8_h2f(bytes.fromhex(data_hex)) == expected


def test_crc8_h2f_check_value() -> None:
    assert e2e.crc8_h2f(b"123456789") == 0xDF


def test_profile2_vector_all_zero_data_ids() -> None:
    protection = e2e.Profile2((0,) * 16)
    assert protection.protect(bytes(8), counter=1) == bytes.fromhex("45 01 00 00 00 00 00 00")


@pytest.mark.parametrize(("counter", "expected_hex"), [
    (1, "61 01 02 03 04 05 06 07"),
    (2, "BC 02 02 03 04 05 06 07"),
])
def test_profile2_vectors_data_id_list_0_to_15(counter: int, expected_hex: str) -> None:
    protection = e2e.Profile2(tuple(range(16)))
    frame = protection.protect(bytes(range(8)), counter=counter)
    assert frame == bytes.fromhex(expected_hex)
    assert protection.crc_is_valid(frame)
    assert e2e.counter_of(frame) == counter


def test_protect_keeps_the_high_nibble_of_byte_1() -> None:
    protection = e2e.Profile2(tuple(range(16)))
    frame = protection.protect(bytes([0, 0xA0, 1, 2, 3, 4, 5, 6]), counter=7)
    assert frame[1] == 0xA7
    assert protection.crc_is_valid(frame)


@pytest.mark.parametrize("bit", range(64))
def test_every_single_bit_flip_breaks_the_crc(bit: int) -> None:
    protection = e2e.Profile2(tuple(range(0x10, 0x20)))
    frame = bytearray(protection.protect(bytes.fromhex("00 00 11 22 33 44 55 66"), counter=3))
    frame[bit // 8] ^= 1 << (bit % 8)
    assert not protection.crc_is_valid(bytes(frame))


def test_same_payload_under_another_data_id_list_fails() -> None:
    sender = e2e.Profile2(tuple(range(0x10, 0x20)))
    other = e2e.Profile2(tuple(range(0x20, 0x30)))
    frame = sender.protect(bytes(8), counter=5)
    assert sender.crc_is_valid(frame)
    assert not other.crc_is_valid(frame)


def test_counter_helpers_wrap_at_16() -> None:
    assert e2e.next_counter(14) == 15
    assert e2e.next_counter(15) == 0
    assert e2e.counter_delta(15, 0) == 1
    assert e2e.counter_delta(3, 3) == 0
    assert e2e.counter_delta(3, 2) == 15


def test_data_id_list_is_parsed_from_the_dbc_attribute_text() -> None:
    text = ",".join(f"0x{value:02X}" for value in range(0x30, 0x40))
    assert e2e.Profile2.from_text(text).data_id_list == tuple(range(0x30, 0x40))


@pytest.mark.parametrize("data_ids", [tuple(range(15)), (256,) * 16, (-1,) * 16])
def test_bad_data_id_lists_are_rejected(data_ids: tuple[int, ...]) -> None:
    with pytest.raises(e2e.E2eConfigurationError, match="Data"):
        e2e.Profile2(data_ids)


def test_bad_counter_and_short_payload_are_rejected() -> None:
    protection = e2e.Profile2((0,) * 16)
    with pytest.raises(e2e.E2eConfigurationError, match=r"counter is an integer 0\.\.15, got 16"):
        protection.protect(bytes(8), counter=16)
    with pytest.raises(e2e.E2eConfigurationError, match="at least 2 bytes"):
        protection.protect(b"\x00", counter=1)
    with pytest.raises(e2e.E2eConfigurationError, match="comma-separated"):
        e2e.Profile2.from_text("0x10;0x11")
