"""SecOC-style authentication of the supervisor request: truncated CMAC-AES-128 and freshness.

Frame layout (``SupervisorRequest`` of ``dbc/pneusus.dbc``, 8 bytes)::

    byte 0      E2E Profile 2 CRC over bytes 1..7 and the Data ID (covers freshness and MAC)
    byte 1      E2E counter (low nibble), RequestEnable (bit 12)
    byte 2      RequestController
    byte 3      truncated freshness value: the 8 least significant bits of the 32-bit FV
    bytes 4..7  truncated authenticator: the first 4 bytes of the CMAC, in that order

Authenticator: ``CMAC-AES-128(key, DataID (16 bit) | bytes 1..2 | FV (32 bit))``, big-endian,
truncated to its first 32 bits (RFC 4493 CMAC, computed by the ``cryptography`` package). The
Data ID is the frame's E2E Data ID (``DataIDList[counter]``, 0x30..0x3F). This is exactly the
data layout of :func:`cantools.autosar.secoc.compute_authenticator` with a secured payload of
the two bytes after the CRC byte, ``freshness_bit_length`` 32, ``freshness_tx_bit_length`` 8
and ``auth_tx_bit_length`` 32 (the tests check it byte for byte against cantools); cantools'
helpers themselves need SecOC properties that only ARXML carries, so they are not called here.
The MAC is computed first, then the E2E CRC; a receiver checks length, CRC and ranges (codec),
the E2E counter (receive monitor), and only then freshness and MAC.

Freshness (document of record)
------------------------------
* The sender keeps a 32-bit freshness counter and increments it by one for every request it
  sends, periodic repeats included (the first request carries FV 1). It must never reuse a
  value with the same key: a sender that restarts continues from a persisted value.
* The receiver keeps the latest accepted FV. For a received truncated value ``t`` it tries the
  candidates FV > latest with FV = t (mod 256), smallest first, at most ``verify_attempts``
  of them (default 4): up to ``256 * verify_attempts`` requests (1024, 102 s at 10 Hz) may have
  been lost in between. The first candidate whose MAC matches is accepted and becomes the
  latest. A forged frame passes with a probability of at most ``verify_attempts / 2**32``.
* Otherwise the frame is rejected: *stale* if its MAC matches the one candidate in
  ``[latest - 255, latest]`` (an authentic request replayed or delayed), else *forged*.
* Restart of the daemon: it persists the latest accepted FV
  (:class:`pneusus_hil.daemon.authentication.FreshnessStore`) and starts from it, so a replay of
  any request sent before the restart is still rejected, and the supervisor's next request is
  accepted at once (its FV is larger by one plus the requests lost while the daemon was down;
  a supervisor sends only while it receives ControllerStatus, so that gap stays small). With no
  stored value (first start, new key) the latest FV is 0. If the gap is larger than the
  window, or the store is lost while the key is kept, resynchronise by installing a new key on
  both sides (the sender's FV restarts at 1); never reset a counter under the same key.
* FV 2**32 - 1 is the last one; after it the key must be changed (13.6 years at 10 Hz).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import hmac
import struct
from dataclasses import dataclass

import can
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import ControllerSelection, SupervisorRequest

KEY_LENGTH_BYTES = 16
"""AES-128 key length."""

FRESHNESS_BITS = 32
"""Length of the full freshness value covered by the MAC."""

FRESHNESS_TX_BITS = 8
"""Freshness bits sent in the frame (byte 3)."""

AUTHENTICATOR_BYTES = 4
"""The CMAC is truncated to its first 32 bits (bytes 4..7)."""

MAXIMUM_FRESHNESS_VALUE = (1 << FRESHNESS_BITS) - 1

DEFAULT_VERIFY_ATTEMPTS = 4
"""Candidates tried per frame: a gap of up to 4 * 256 lost requests is resynchronised."""

_TX_MODULO = 1 << FRESHNESS_TX_BITS
_SECURED_BYTES = slice(1, 3)


class SecOcKey:
    """A 16-byte AES-128 key; its ``repr`` never shows the key material."""

    def __init__(self, material: bytes) -> None:
        if not isinstance(material, bytes | bytearray) or len(material) != KEY_LENGTH_BYTES:
            raise ValueError(f"an AES-128 key is {KEY_LENGTH_BYTES} bytes")
        self._cmac = cmac.CMAC(algorithms.AES128(bytes(material)))
        self.key_id = hashlib.sha256(b"pneusus-hil key id\x00" + bytes(material)).hexdigest()[:16]
        """A public fingerprint of the key (16 hex digits) that ties stored freshness to it."""

    def __repr__(self) -> str:
        return f"SecOcKey(key_id={self.key_id!r})"

    def cmac(self, data: bytes) -> bytes:
        """The full 16-byte CMAC-AES-128 of ``data`` (RFC 4493)."""
        context = self._cmac.copy()
        context.update(data)
        return context.finalize()


def authenticator_data(data_id: int, secured: bytes, freshness_value: int,
                       freshness_bits: int = FRESHNESS_BITS) -> bytes:
    """The bytes the MAC covers: Data ID (16 bit), the secured bytes, the full FV
    (``freshness_bits``, a multiple of 8: 32 for the request, 64 for the frame streams),
    big-endian: cantools' ``compute_authenticator`` layout."""
    maximum = (1 << freshness_bits) - 1
    if not 0 <= freshness_value <= maximum:
        raise ValueError(f"a freshness value is 0..{maximum}, got {freshness_value}")
    return (struct.pack(">H", data_id) + bytes(secured)
            + freshness_value.to_bytes(freshness_bits // 8, "big"))


def authenticator(key: SecOcKey, data_id: int, secured: bytes, freshness_value: int,
                  freshness_bits: int = FRESHNESS_BITS) -> int:
    """The truncated authenticator as the value of an Intel (little-endian) 32-bit signal.

    The first CMAC byte is the signal's first byte (byte 4 of the request and of the
    authentication frames), so the wire carries the first 4 CMAC bytes in order.
    """
    mac = key.cmac(authenticator_data(data_id, secured, freshness_value, freshness_bits))
    return int.from_bytes(mac[:AUTHENTICATOR_BYTES], "little")


def freshness_candidates(latest: int, truncated: int, tx_bits: int, attempts: int,
                         maximum: int, lower_bound: int = 0) -> tuple[list[int], int]:
    """Full freshness values that a received truncated value ``truncated`` can stand for.

    Returns the candidates newer than ``latest`` (and at least ``lower_bound``) whose
    ``tx_bits`` least significant bits are ``truncated``, smallest first, at most ``attempts``
    of them and none above ``maximum``; and the one older value with those bits just below
    the first candidate (``< 1`` when there is none), used to tell a replay (*stale*) from a
    forgery. One implementation for the request and the frame streams.
    """
    modulo = 1 << tx_bits
    base = max(latest + 1, lower_bound)
    first = base + (truncated % modulo - base) % modulo
    candidates = [first + attempt * modulo for attempt in range(attempts)]
    return [value for value in candidates if value <= maximum], first - modulo


class RequestSender:
    """The supervisor side: E2E counter, freshness counter and MAC for each request it sends.

    ``freshness_value`` is the last value sent (0 before the first request with this key).
    """

    def __init__(self, codec: Codec, key: SecOcKey, freshness_value: int = 0) -> None:
        self._codec = codec
        self._key = key
        self._spec = codec.spec(SupervisorRequest)
        assert self._spec.e2e is not None
        self._profile = self._spec.e2e
        self.freshness_value = freshness_value
        self._counter = 0

    def secure(self, request: SupervisorRequest, freshness_value: int) -> SupervisorRequest:
        """``request`` (its E2E counter already set) with FV and authenticator filled in."""
        unsecured = dataclasses.replace(request, freshness_value=0, authenticator=0)
        secured = self._codec.encode(unsecured)[_SECURED_BYTES]
        data_id = self._profile.data_id(request.counter)
        return dataclasses.replace(
            request,
            freshness_value=freshness_value % _TX_MODULO,
            authenticator=authenticator(self._key, data_id, secured, freshness_value),
        )

    def pack(self, enable_requested: bool, controller: ControllerSelection,
             timestamp_s: float = 0.0) -> can.Message:
        """The next request as a :class:`can.Message` (next E2E counter, next FV)."""
        if self.freshness_value >= MAXIMUM_FRESHNESS_VALUE:
            raise ValueError("the freshness counter is exhausted: change the key")
        self._counter = e2e.next_counter(self._counter)
        self.freshness_value += 1
        request = SupervisorRequest(enable_requested, controller, counter=self._counter)
        return self._codec.to_message(self.secure(request, self.freshness_value), timestamp_s)


class Verdict(enum.Enum):
    """Outcome of verifying one request that already passed the E2E checks."""

    ACCEPTED = "accepted"
    FORGED = "forged"
    """No candidate freshness value makes the MAC match."""
    STALE = "stale"
    """Authentic, but its freshness is not newer than the latest accepted one (a replay)."""


@dataclass(frozen=True)
class VerifierCounts:
    """Verification outcomes since start."""

    accepted: int = 0
    forged: int = 0
    stale: int = 0

    @property
    def rejected(self) -> int:
        """Forged plus stale requests."""
        return self.forged + self.stale


class RequestVerifier:
    """The daemon side: checks MAC and freshness of requests (pure; see the module docstring).

    Args:
        codec: the CAN codec (for the request's Data ID list).
        key: the shared key.
        latest_freshness_value: the latest accepted FV, e.g. loaded after a restart (0: none).
        verify_attempts: freshness candidates tried per frame (1..256).
    """

    def __init__(self, codec: Codec, key: SecOcKey, latest_freshness_value: int = 0,
                 verify_attempts: int = DEFAULT_VERIFY_ATTEMPTS) -> None:
        if not 0 <= latest_freshness_value <= MAXIMUM_FRESHNESS_VALUE:
            raise ValueError(f"a freshness value is 0..{MAXIMUM_FRESHNESS_VALUE}, "
                             f"got {latest_freshness_value}")
        if not 1 <= verify_attempts <= 256:
            raise ValueError(f"verify_attempts is 1..256, got {verify_attempts}")
        profile = codec.spec(SupervisorRequest).e2e
        assert profile is not None
        self._profile = profile
        self._key = key
        self._attempts = verify_attempts
        self.latest_freshness_value = latest_freshness_value
        self._counts = {verdict: 0 for verdict in Verdict}

    @property
    def key_id(self) -> str:
        """Fingerprint of the key in use."""
        return self._key.key_id

    @property
    def counts(self) -> VerifierCounts:
        """Outcomes so far."""
        return VerifierCounts(
            accepted=self._counts[Verdict.ACCEPTED],
            forged=self._counts[Verdict.FORGED],
            stale=self._counts[Verdict.STALE],
        )

    def verify(self, data: bytes, request: SupervisorRequest) -> Verdict:
        """Verify ``request``, decoded from the 8-byte payload ``data`` (E2E already checked)."""
        verdict = self._verdict(bytes(data), request)
        self._counts[verdict] += 1
        return verdict

    def _verdict(self, data: bytes, request: SupervisorRequest) -> Verdict:
        data_id = self._profile.data_id(request.counter)
        secured = data[_SECURED_BYTES]
        candidates, older = freshness_candidates(
            self.latest_freshness_value, request.freshness_value, FRESHNESS_TX_BITS,
            self._attempts, MAXIMUM_FRESHNESS_VALUE,
        )
        for candidate in candidates:
            if self._matches(data_id, secured, candidate, request.authenticator):
                self.latest_freshness_value = candidate
                return Verdict.ACCEPTED
        # older: the one value in [latest - 255, latest] with these bits
        if older >= 1 and self._matches(data_id, secured, older, request.authenticator):
            return Verdict.STALE
        return Verdict.FORGED

    def _matches(self, data_id: int, secured: bytes, freshness_value: int, received: int) -> bool:
        expected = authenticator(self._key, data_id, secured, freshness_value)
        return hmac.compare_digest(expected.to_bytes(4, "little"), received.to_bytes(4, "little"))
