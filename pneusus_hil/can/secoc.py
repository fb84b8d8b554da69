"""SecOC-style authentication: truncated CMAC-AES-128 and freshness, for the supervisor request
and (optionally) for the sensor and valve-command streams. One CMAC, one freshness
reconstruction (:func:`freshness_candidates`), two frame layouts.

Supervisor request
==================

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

Sensor and valve-command streams (optional)
===========================================

An 8-byte sensor frame has 4 free bits, so its MAC travels in a frame of its own, sent right
after the data frame by the same node, at the same rate (``SensorAuthentication`` 0x101 after
``CornerSensor`` 0x100; ``CommandAuthentication`` 0x111 after ``ValveCommand`` 0x110). The data
frames stay byte for byte as they are (E2E Profile 2 unchanged), so a receiver that does not
authenticate still works, and the option costs one frame per period and stream
(``pneusus-hil dbc-report`` lists the load with and without). Authentication frame, no E2E
(the MAC protects it)::

    bytes 0..3  truncated freshness value: the 32 least significant bits of the 64-bit FV (Intel)
    bytes 4..7  truncated authenticator: the first 4 bytes of the CMAC, in that order

Authenticator: ``CMAC-AES-128(key, DataID (16 bit) | secured (7 bytes) | FV (64 bit))``,
big-endian, truncated to 32 bits, where DataID is the data frame's identifier (0x0100, 0x0110:
never one of the request's 0x30..0x3F, so a MAC of one kind never verifies as another) and
*secured* is bytes 1..7 of the data frame with its E2E counter (low nibble of byte 1) set to 0.
That is cantools' ``compute_authenticator`` with ``payload_length`` 7,
``freshness_bit_length`` 64 (checked in the tests). The E2E counter and CRC are left out
because the daemon's send path (the service's packer) writes them after the core has built the
command; the FV, not the counter, is what makes a frame fresh. A receiver buffers the last
:data:`STREAM_CANDIDATES` data frames of the stream unchecked (they move no receive state) and,
for each authentication frame, tries them newest first; only the data frame whose MAC matches
goes on to the receive monitor (length, CRC, E2E counter, ranges) and to the controller. An
authentication frame that arrives before its data frame does not match and is rejected; the
period is then missing, as a lost frame.

Freshness of a 500 Hz stream (document of record)
-------------------------------------------------

* **Sender**: FV_k = max(FV_k-1 + 1, floor(wall-clock time * :data:`FRESHNESS_TICKS_PER_S`)),
  with the wall clock in s since 1970 (8192 ticks/s: about 16 per frame at 500 Hz). So it is
  a monotonic counter per frame that never lags the wall clock: a restarted sender (emulator or
  daemon) continues above every value it used before without storing anything, as long as
  its clock did not step back across the restart (then the receiver rejects its frames as
  stale until the clock has caught up; never accepts an old one). No sender can outrun the
  clock: that would take more than 8192 frames per second. 64 bits last beyond the year 30000.
* **Receiver**: it keeps the latest accepted FV. For a received truncated value ``t`` it takes
  the one candidate FV >= max(latest + 1, own wall clock * 8192 - 2**31) with FV = t (mod
  2**32): one CMAC per buffered data frame. So any number of lost frames, and any outage, is
  resynchronised at the first frame, as long as the sender's clock is not more than
  2**31 / 8192 s (72.8 h) behind the receiver's, or the gap since the latest accepted frame is
  less than 2**32 ticks (145 h). A lost frame costs its period only (the daemon bridges up to
  two on its held estimate); the next frame is accepted.
* **Replay**: a frame whose MAC matches only with an FV <= latest is *stale* and rejected; a
  replayed frame never reaches the controller (each FV is accepted once, in increasing order).
* **Receiver restart**: the receiver persists a lease, ``latest + lease`` (1 s of ticks),
  *before* it accepts an FV beyond the stored one (one write per second at most), and
  restarts with latest = the stored lease. So every frame it accepted before a crash stays
  rejected afterwards, and the sender's frames are accepted again at most 1 s (of ticks)
  after the last accepted one, in practice at once (a restart takes longer than that). A
  receiver without a store (the emulator without a freshness file) starts at 0 and would,
  until the first genuine frame, accept a frame recorded before its restart.
* A forged authentication frame passes with a probability of at most
  :data:`STREAM_CANDIDATES` / 2**32 (and its data frame must still pass the E2E checks). A
  wrong clock far in the future poisons the stored lease: change the key on every node.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import hmac
import math
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import AuthenticationFrame, ControllerSelection, SupervisorRequest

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


# --- sensor and valve-command streams ------------------------------------------------------

STREAM_FRESHNESS_BITS = 64
"""Length of the full freshness value of a stream (never exhausted)."""

STREAM_FRESHNESS_TX_BITS = 32
"""Freshness bits sent in the authentication frame (bytes 0..3)."""

MAXIMUM_STREAM_FRESHNESS_VALUE = (1 << STREAM_FRESHNESS_BITS) - 1

FRESHNESS_TICKS_PER_S = 8192
"""A stream's FV is never below the sender's wall-clock time in these units."""

STREAM_CANDIDATES = 4
"""Data frames of a stream buffered for the next authentication frame (newest tried first)."""

DEFAULT_LEASE_S = 1.0
"""The receiver stores its latest FV ahead by this much wall-clock time (in ticks)."""

_STREAM_FRAME_BYTES = 8
_STREAM_TX_MODULO = 1 << STREAM_FRESHNESS_TX_BITS

WallClock = Callable[[], float]
"""Seconds since 1970 (``time.time``); injected so tests run on their own clock."""


def stream_secured_bytes(data: bytes | bytearray) -> bytes:
    """What a stream MAC covers of a data frame: bytes 1..7, the E2E counter nibble cleared."""
    if len(data) != _STREAM_FRAME_BYTES:
        raise ValueError(f"a secured stream frame is {_STREAM_FRAME_BYTES} bytes, got {len(data)}")
    secured = bytearray(data[1:])
    secured[0] &= 0xF0
    return bytes(secured)


def _authentication_type(codec: Codec, frame_type: type) -> tuple[int, type]:
    """The Data ID (the data frame's identifier) and the authentication frame type."""
    data_id = codec.spec(frame_type).arbitration_id
    for spec in codec.specs:
        if spec.authenticates is frame_type:
            return data_id, spec.frame_type
    raise ValueError(f"the DBC has no authentication frame for {frame_type.__name__}")


class StreamSender:
    """Sending side of a stream: the authentication frame for each data frame it sends.

    Args:
        key: the shared key.
        data_id: the stream's Data ID (the data frame's identifier).
        authentication_type: the frame type to build (e.g. ``SensorAuthenticationFrame``).
        wall_clock: seconds since 1970; the FV never lags it (see the module docstring).
    """

    def __init__(self, key: SecOcKey, data_id: int, authentication_type: type,
                 wall_clock: WallClock = time.time) -> None:
        self._key = key
        self.data_id = data_id
        self._type = authentication_type
        self._wall_clock = wall_clock
        self.freshness_value = 0
        """The last FV sent (0 before the first frame)."""

    @classmethod
    def for_frame(cls, codec: Codec, frame_type: type, key: SecOcKey,
                  wall_clock: WallClock = time.time) -> StreamSender:
        """The sender of the stream of ``frame_type`` (SensorFrame or ValveCommandFrame)."""
        data_id, authentication_type = _authentication_type(codec, frame_type)
        return cls(key, data_id, authentication_type, wall_clock)

    def authenticate(self, data: bytes | bytearray) -> AuthenticationFrame:
        """The authentication frame for the 8-byte data frame ``data`` (next FV).

        ``data`` may carry any E2E counter and CRC (they are not covered).
        """
        floor = math.floor(self._wall_clock() * FRESHNESS_TICKS_PER_S)
        freshness_value = max(self.freshness_value + 1, floor)
        if freshness_value > MAXIMUM_STREAM_FRESHNESS_VALUE:
            raise ValueError("the stream freshness counter is exhausted: change the key")
        self.freshness_value = freshness_value
        mac = authenticator(self._key, self.data_id, stream_secured_bytes(data),
                            freshness_value, STREAM_FRESHNESS_BITS)
        return self._type(freshness_value % _STREAM_TX_MODULO, mac)


@dataclass(frozen=True)
class StreamCounts:
    """Outcomes of a stream verifier since start."""

    accepted: int = 0
    """Authentication frames that matched a buffered data frame with a fresh FV."""
    forged: int = 0
    """Authentication frames that matched no buffered data frame with any plausible FV
    (forged, injected, or their data frame was lost or came after them)."""
    stale: int = 0
    """Authentic, but not newer than the latest accepted FV: a replay or a late frame."""
    unpersisted: int = 0
    """Authentic and fresh, rejected because the freshness lease could not be stored."""
    unauthenticated_data: int = 0
    """Data frames that no authentication frame vouched for (dropped, never decoded)."""


FreshnessPersistence = Callable[[int], bool]
"""Stores a freshness lease durably; returns False when it could not (the frame is then
rejected, so a crash can never re-open a value already accepted)."""


class StreamVerifier:
    """Receiving side of a stream: pairs data frames with authentication frames (pure apart
    from the injected wall clock and ``persist``; see the module docstring).

    Args:
        key: the shared key.
        data_id: the stream's Data ID (the data frame's identifier).
        latest_freshness_value: the stored lease after a restart (0: none).
        wall_clock: seconds since 1970, for the lower bound of the freshness window.
        persist: stores a lease before an FV beyond the stored one is accepted (``None``:
            nothing is stored).
        lease_s: how far ahead the stored lease is, in seconds of ticks.
        candidates: data frames buffered (1..16).
    """

    def __init__(self, key: SecOcKey, data_id: int, *, latest_freshness_value: int = 0,
                 wall_clock: WallClock = time.time, persist: FreshnessPersistence | None = None,
                 lease_s: float = DEFAULT_LEASE_S, candidates: int = STREAM_CANDIDATES) -> None:
        if not 0 <= latest_freshness_value <= MAXIMUM_STREAM_FRESHNESS_VALUE:
            raise ValueError(f"a stream freshness value is 0..{MAXIMUM_STREAM_FRESHNESS_VALUE}, "
                             f"got {latest_freshness_value}")
        if not 1 <= candidates <= 16:
            raise ValueError(f"candidates is 1..16, got {candidates}")
        if not (math.isfinite(lease_s) and 0.0 <= lease_s <= 3600.0):
            raise ValueError(f"lease_s is 0..3600 s, got {lease_s}")
        self._key = key
        self.data_id = data_id
        self._wall_clock = wall_clock
        self._persist = persist
        self._lease_ticks = math.ceil(lease_s * FRESHNESS_TICKS_PER_S)
        self.latest_freshness_value = latest_freshness_value
        self._stored = latest_freshness_value
        self._data: deque[bytes] = deque()
        self._capacity = candidates
        self._counts = StreamCounts()

    @classmethod
    def for_frame(cls, codec: Codec, frame_type: type, key: SecOcKey,
                  **options: object) -> StreamVerifier:
        """The verifier of the stream of ``frame_type``; ``options`` as the constructor's."""
        data_id, _ = _authentication_type(codec, frame_type)
        return cls(key, data_id, **options)  # type: ignore[arg-type]

    @property
    def key_id(self) -> str:
        """Fingerprint of the key in use."""
        return self._key.key_id

    @property
    def counts(self) -> StreamCounts:
        """Outcomes so far."""
        return self._counts

    @property
    def stored_freshness_value(self) -> int:
        """The lease as last stored (what a restart starts from)."""
        return self._stored

    def reject_malformed(self) -> None:
        """Count an authentication frame that could not be decoded (wrong length) as forged."""
        self._count(forged=1)

    def on_data(self, data: bytes | bytearray) -> None:
        """Buffer a received data frame of the stream (unchecked; moves no receive state)."""
        if len(data) != _STREAM_FRAME_BYTES:
            self._count(unauthenticated_data=1)
            return
        if len(self._data) == self._capacity:
            self._data.popleft()
            self._count(unauthenticated_data=1)
        self._data.append(bytes(data))

    def verify(self, freshness_value: int, received: int) -> bytes | None:
        """Check one authentication frame (truncated FV, truncated MAC as the signal value).

        Returns the authenticated data frame (8 bytes, as received) or ``None``.
        """
        hint = (math.floor(self._wall_clock() * FRESHNESS_TICKS_PER_S)
                - (_STREAM_TX_MODULO >> 1))
        candidates, older = freshness_candidates(
            self.latest_freshness_value, freshness_value, STREAM_FRESHNESS_TX_BITS, 1,
            MAXIMUM_STREAM_FRESHNESS_VALUE, lower_bound=hint,
        )
        buffered = list(enumerate(self._data))[::-1]  # newest first
        for candidate in candidates:
            for index, data in buffered:
                if self._matches(data, candidate, received):
                    return self._accept(index, data, candidate)
        if older >= 1 and any(self._matches(data, older, received) for _, data in buffered):
            self._count(stale=1)
            return None
        self._count(forged=1)
        return None

    def _accept(self, index: int, data: bytes, freshness_value: int) -> bytes | None:
        if self._persist is not None and freshness_value > self._stored:
            lease = min(freshness_value + self._lease_ticks, MAXIMUM_STREAM_FRESHNESS_VALUE)
            if not self._persist(lease):
                self._count(unpersisted=1)
                return None
            self._stored = lease
        self.latest_freshness_value = freshness_value
        for _ in range(index + 1):  # this one and every older one
            self._data.popleft()
        self._count(accepted=1, unauthenticated_data=index)
        return data

    def _matches(self, data: bytes, freshness_value: int, received: int) -> bool:
        expected = authenticator(self._key, self.data_id, stream_secured_bytes(data),
                                 freshness_value, STREAM_FRESHNESS_BITS)
        return hmac.compare_digest(expected.to_bytes(4, "little"),
                                   (received & 0xFFFFFFFF).to_bytes(4, "little"))

    def _count(self, **increments: int) -> None:
        self._counts = dataclasses.replace(self._counts, **{
            name: getattr(self._counts, name) + value for name, value in increments.items()
        })
