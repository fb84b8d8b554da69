"""AUTOSAR E2E Profile 2 for classic CAN frames: one implementation for sender and receiver.

Layout (AUTOSAR E2E Profile 2, as used by every protected frame of ``dbc/pneusus.dbc``):

* byte 0: CRC-8H2F (polynomial 0x2F, initial value 0xFF, final xor 0xFF) over bytes 1..n-1
  followed by the Data ID byte;
* byte 1, low nibble: the counter 0..15, incremented by one per transmission;
* Data ID = ``DataIDList[counter]``, a list of 16 bytes per message.

The CRC is the one of :mod:`cantools.autosar.end_to_end` (CRC-8/AUTOSAR of the crccheck
package that cantools calls; the ``Message`` form of those helpers needs E2E settings that only
ARXML carries). cantools computes it bit by bit in Python (7 us a frame here, three times per
control period); this module computes the same CRC with a 256-entry register table that is
derived from that same crccheck class when the module is loaded (1 us), and the tests check
it against :func:`cantools.autosar.end_to_end.compute_profile2_crc` for every Data ID.
This module adds the counter handling and a typed description of one message's protection.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from cantools.autosar import end_to_end
from crccheck.crc import Crc8Autosar

from pneusus_hil.errors import PneususError

COUNTER_MODULO = 16
"""The Profile 2 counter runs 0..15 and wraps."""

DATA_ID_LIST_LENGTH = 16
"""One Data ID per counter value."""

_CRC_INITIAL = 0xFF
_CRC_FINAL_XOR = 0xFF


def _register_table() -> tuple[int, ...]:
    """The CRC-8/AUTOSAR register update per byte, from crccheck's own class (the one cantools
    uses): for one byte x, crc = table[0xFF ^ x] ^ 0xFF, so table[i] = crc(i ^ 0xFF) ^ 0xFF."""
    return tuple(int(Crc8Autosar.calc(bytes([index ^ _CRC_INITIAL]))) ^ _CRC_FINAL_XOR
                 for index in range(256))


_REGISTER_TABLE = _register_table()


def profile2_crc(frame: bytes | bytearray, data_id: int) -> int:
    """The Profile 2 CRC of ``frame`` (bytes 1.. then ``data_id``): the value of
    :func:`cantools.autosar.end_to_end.compute_profile2_crc`, table-driven."""
    table = _REGISTER_TABLE
    crc = _CRC_INITIAL
    for byte in frame[1:]:  # a copy of 7 bytes is cheaper than a memoryview (0.35 / 0.52 us)
        crc = table[crc ^ byte]
    return table[crc ^ data_id] ^ _CRC_FINAL_XOR


class E2eConfigurationError(PneususError, ValueError):
    """A Data ID list or a payload does not fit Profile 2."""


@dataclass(frozen=True)
class Profile2:
    """E2E Profile 2 settings of one message: its 16 Data IDs, one per counter value."""

    data_id_list: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.data_id_list) != DATA_ID_LIST_LENGTH:
            raise E2eConfigurationError(
                f"a Profile 2 DataIDList needs {DATA_ID_LIST_LENGTH} entries, "
                f"got {len(self.data_id_list)}"
            )
        for data_id in self.data_id_list:
            if isinstance(data_id, bool) or not isinstance(data_id, int) or not 0 <= data_id <= 255:
                raise E2eConfigurationError(
                    f"a Profile 2 Data ID is one byte 0..255, got {data_id!r}"
                )

    @classmethod
    def from_text(cls, text: str) -> Profile2:
        """Parse a DataIDList written as comma-separated integers (``"0x10,0x11,..."``)."""
        try:
            values = tuple(int(item.strip(), 0) for item in text.split(",") if item.strip())
        except ValueError:
            raise E2eConfigurationError(
                f"DataIDList {text!r} is not a comma-separated list of integers"
            ) from None
        return cls(values)

    def data_id(self, counter: int) -> int:
        """The Data ID used with ``counter`` (0..15)."""
        return self.data_id_list[_checked_counter(counter)]

    def protect(self, payload: bytes | bytearray, counter: int) -> bytes:
        """Write ``counter`` into byte 1 (low nibble) and the CRC into byte 0; return the frame.

        Bytes 2.. and the high nibble of byte 1 are kept as they are.
        """
        _check_payload(payload)
        counter = _checked_counter(counter)
        frame = bytearray(payload)
        frame[1] = (frame[1] & 0xF0) | counter
        frame[0] = profile2_crc(frame, self.data_id_list[counter])
        return bytes(frame)

    def crc_is_valid(self, frame: bytes | bytearray) -> bool:
        """True when byte 0 is the CRC of the frame with the Data ID of its own counter."""
        _check_payload(frame)
        return frame[0] == profile2_crc(frame, self.data_id_list[frame[1] & 0x0F])


def counter_of(frame: bytes | bytearray) -> int:
    """The Profile 2 counter of a frame (low nibble of byte 1)."""
    _check_payload(frame)
    return frame[1] & 0x0F


def next_counter(counter: int) -> int:
    """The counter a sender writes after ``counter`` (wraps 15 -> 0)."""
    return (_checked_counter(counter) + 1) % COUNTER_MODULO


def counter_delta(previous: int, received: int) -> int:
    """How far ``received`` is ahead of ``previous``, modulo 16 (0 = repeated, 1 = in order)."""
    return (_checked_counter(received) - _checked_counter(previous)) % COUNTER_MODULO


def crc8_h2f(data: bytes | bytearray) -> int:
    """Plain CRC-8H2F of ``data`` (at least two bytes), computed with cantools' Profile 2 helper.

    Profile 2 appends the Data ID after bytes 1..n-1, so the plain CRC of ``b1..bn`` is the
    Profile 2 CRC of ``00 b1..b(n-1)`` with Data ID ``bn``. Used to test against the AUTOSAR
    CRC library vectors.
    """
    if len(data) < 2:
        raise E2eConfigurationError("this CRC-8H2F helper needs at least two bytes")
    crc = end_to_end.compute_profile2_crc(b"\x00" + bytes(data[:-1]), data[-1])
    assert crc is not None
    return crc


def _checked_counter(counter: int) -> int:
    if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter < 16:
        raise E2eConfigurationError(f"a Profile 2 counter is an integer 0..15, got {counter!r}")
    return counter


def _check_payload(payload: Sequence[int]) -> None:
    if len(payload) < 2:
        raise E2eConfigurationError(
            f"a Profile 2 frame needs at least 2 bytes (CRC, counter), got {len(payload)}"
        )
