"""Per-message receive validity (the practice of opendbc's CANParser), pure: time is passed in.

For every watched message the monitor checks, in this order: length (the DBC length), the E2E
Profile 2 CRC, the E2E counter, and every decoded value against its DBC range. A frame that
fails any check never updates a value. Timeouts come from the expected period (``GenMsgCycleTime``
of the DBC; the control period for frames that follow the control rate).

Counter rules (AUTOSAR Profile 2 state machine; ``delta`` = received - last accepted, mod 16):

* ``delta == 0``: repeated, rejected;
* ``delta == 1``: in order, accepted;
* ``2 <= delta <= max_delta_counter`` (default 2): frames were lost, the newer frame is accepted
  and counted as *skipped* (``lost_frames`` += delta - 1); ``max_delta_counter = 1`` rejects it;
* ``max_delta_counter < delta < 8``: a jump, rejected, and the counter resynchronises on it so
  the next consecutive frame is accepted;
* ``delta >= 8``: older than the last accepted frame (udp_multicast can reorder), rejected
  without resynchronising, so a late frame never overwrites a newer value.

After a timeout (or before the first frame) the next intact frame is accepted as the initial one.

Validity numbers (document of record):

* failure score per message: +1 for each failed or skipped frame, -1 for each in-order frame,
  saturating in 0..5; the message turns unhealthy when the score reaches 5 and healthy again only
  when it is back at 0 (hysteresis: at least 5 in-order frames);
* a message is valid while it is healthy, has been received, and its last accepted frame is at
  most ``timeout_periods`` (default 3, allowed 1.5..3; up to 7 as the hard stop of a daemon
  that bridges longer gaps on its model-based prediction, ``bridge_limit_periods``) periods old;
* aggregate validity (:meth:`ReceiveMonitor.check`) drops at once when any watched message is
  invalid and returns only after 5 consecutive checks with every watched message valid.

opendbc debounces the other way (aggregate invalid only after 5 bad cycles, timeouts of 10
periods); for a valve loop stale data must stop the controller at once, so here the hysteresis
is on recovery.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field

import can

from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec, CodecError, MessageSpec
from pneusus_hil.can.frames import Frame, ReceiveDiagnosticsFrame
from pneusus_hil.errors import ConfigError

MAXIMUM_TIMEOUT_PERIODS = 7.0
"""The longest timeout (in expected periods): a gap the E2E counter can still bridge."""


@dataclass(frozen=True)
class MonitorSettings:
    """Receive-monitor parameters; the defaults are the project's validity numbers."""

    timeout_periods: float = 3.0
    """Timeout in expected periods, 1.5..7 (control-relevant frames time out within 3 periods;
    more only as the hard stop of the daemon's model-based bridging, at most the counter gap
    of 7 that ``max_delta_counter`` can accept)."""
    max_delta_counter: int = 2
    """Largest accepted counter step (AUTOSAR MaxDeltaCounter), 1..7."""
    failure_score_limit: int = 5
    """Failure score at which a message turns unhealthy (and its saturation value)."""
    recovery_checks: int = 5
    """Consecutive all-valid checks before the aggregate validity returns."""
    control_period_s: float | None = None
    """Period of the control-rate frames; ``None`` uses the DBC cycle time (2 ms)."""

    def __post_init__(self) -> None:
        if not 1.5 <= self.timeout_periods <= MAXIMUM_TIMEOUT_PERIODS:
            raise ConfigError("timeout_periods", self.timeout_periods,
                              f"allowed: 1.5 to {MAXIMUM_TIMEOUT_PERIODS:g} periods")
        if not 1 <= self.max_delta_counter <= 7:
            raise ConfigError("max_delta_counter", self.max_delta_counter, "allowed: 1 to 7")
        if self.failure_score_limit < 1:
            raise ConfigError("failure_score_limit", self.failure_score_limit, "allowed: >= 1")
        if self.recovery_checks < 1:
            raise ConfigError("recovery_checks", self.recovery_checks, "allowed: >= 1")
        if self.control_period_s is not None and not 0 < self.control_period_s <= 1.0:
            raise ConfigError("control_period_s", self.control_period_s, "allowed: > 0 and <= 1 s")


@dataclass(frozen=True)
class ReceiveCounts:
    """Cumulative counts of each receive outcome."""

    accepted: int = 0
    timeout: int = 0
    """Outages: one count each time a message goes from fresh to timed out."""
    crc: int = 0
    length: int = 0
    repeated: int = 0
    skipped: int = 0
    """Frames accepted after a counter gap."""
    lost_frames: int = 0
    """Frames missing in those gaps."""
    sequence: int = 0
    """Frames rejected for a counter jump or an older counter."""
    out_of_range: int = 0
    unknown_id: int = 0
    """Identifiers not in the DBC (only in totals)."""
    ignored: int = 0
    """DBC frames this monitor does not watch, e.g. own frames echoed by udp_multicast."""

    def __add__(self, other: ReceiveCounts) -> ReceiveCounts:
        return ReceiveCounts(**{
            name.name: getattr(self, name.name) + getattr(other, name.name)
            for name in dataclasses.fields(self)
        })

    @property
    def failures(self) -> int:
        """Rejected frames of watched messages (crc, length, repeated, sequence, range)."""
        return self.crc + self.length + self.repeated + self.sequence + self.out_of_range

    def diagnostics_frame(self) -> ReceiveDiagnosticsFrame:
        """These counts as the ReceiveDiagnostics frame (each saturating at 255)."""
        return ReceiveDiagnosticsFrame.from_totals(
            timeout=self.timeout, crc=self.crc, length=self.length, repeated=self.repeated,
            skipped=self.skipped, sequence=self.sequence, out_of_range=self.out_of_range,
            unknown_id=self.unknown_id,
        )


@dataclass(frozen=True)
class MessageHealth:
    """Snapshot of one watched message as of the last call."""

    name: str
    valid: bool
    healthy: bool
    timed_out: bool
    failure_score: int
    period_s: float | None
    timeout_s: float | None
    last_accepted_t_s: float | None
    counts: ReceiveCounts


@dataclass
class _Tracker:
    spec: MessageSpec
    period_s: float | None
    timeout_s: float | None
    counts: dict[str, int] = field(default_factory=dict)
    latest: Frame | None = None
    last_accepted_t_s: float | None = None
    reference_counter: int | None = None
    failure_score: int = 0
    healthy: bool = True
    timed_out: bool = False

    def add(self, kind: str, amount: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + amount

    @property
    def valid(self) -> bool:
        return self.healthy and self.latest is not None and not self.timed_out


class ReceiveMonitor:
    """Validity of the watched messages of one node; feed it every received frame."""

    def __init__(self, codec: Codec, watch: Iterable[type],
                 settings: MonitorSettings | None = None) -> None:
        self._codec = codec
        self._settings = settings or MonitorSettings()
        self._trackers: dict[type, _Tracker] = {}
        for frame_type in watch:
            spec = codec.spec(frame_type)
            period_s = spec.cycle_time_s
            if spec.follows_control_rate and self._settings.control_period_s is not None:
                period_s = self._settings.control_period_s
            timeout_s = None if period_s is None else period_s * self._settings.timeout_periods
            self._trackers[frame_type] = _Tracker(spec, period_s, timeout_s)
        if not self._trackers:
            raise ValueError("a receive monitor needs at least one message to watch")
        self._by_id: dict[tuple[int, bool], tuple[MessageSpec, _Tracker | None]] = {
            (spec.arbitration_id, spec.is_extended_id): (spec, self._trackers.get(spec.frame_type))
            for spec in codec.specs
        }
        """Every DBC message by identifier, with its tracker (``None``: not watched)."""
        self._max_delta_counter = self._settings.max_delta_counter
        self._unknown_id = 0
        self._ignored = 0
        self._start_t_s: float | None = None
        self._now_s: float | None = None
        self._good_checks = 0
        self._all_valid = False

    def on_message(self, t_s: float, message: can.Message) -> Frame | None:
        """:meth:`on_frame` for a :class:`can.Message`; error and remote frames are ignored."""
        if message.is_error_frame or message.is_remote_frame:
            self._advance(t_s)
            self._ignored += 1
            return None
        return self.on_frame(t_s, message.arbitration_id, bytes(message.data),
                             is_extended_id=message.is_extended_id)

    def on_frame(self, t_s: float, arbitration_id: int, data: bytes | bytearray, *,
                 is_extended_id: bool = False) -> Frame | None:
        """Check one received frame at monotonic time ``t_s`` (s); the decoded frame or ``None``."""
        self._advance(t_s)
        known = self._by_id.get((arbitration_id, is_extended_id))
        if known is None:
            self._unknown_id += 1
            return None
        spec, tracker = known
        if tracker is None:
            self._ignored += 1
            return None
        self._update_timeout(tracker, t_s)
        payload = bytes(data)
        if len(payload) != spec.length_bytes:
            return self._reject(tracker, "length")
        protection = spec.e2e
        outcome, delta, counter = "in_order", 1, None
        if protection is not None:
            if not protection.crc_is_valid(payload):
                return self._reject(tracker, "crc")
            counter = payload[1] & 0x0F  # e2e.counter_of (the length is checked above)
            reference = tracker.reference_counter
            if reference is None:
                outcome = "initial"
            else:
                delta = (counter - reference) % e2e.COUNTER_MODULO
                if delta == 0:
                    return self._reject(tracker, "repeated")
                if delta >= 8:
                    return self._reject(tracker, "sequence")
                if delta > self._max_delta_counter:
                    tracker.reference_counter = counter
                    return self._reject(tracker, "sequence")
                if delta > 1:
                    outcome = "skipped"
        try:  # length and CRC are checked: only the ranges and the fields are left
            frame = self._codec.decode_intact(spec, payload)
        except CodecError as error:
            return self._reject(tracker, error.kind)
        tracker.reference_counter = counter
        tracker.latest = frame
        tracker.last_accepted_t_s = t_s
        tracker.timed_out = False
        tracker.add("accepted")
        if outcome == "skipped":
            tracker.add("skipped")
            tracker.add("lost_frames", delta - 1)
            self._score_up(tracker)
        elif outcome == "in_order":
            self._score_down(tracker)
        return frame

    def check(self, t_s: float) -> bool:
        """Update timeouts and the aggregate validity at ``t_s``; call once per control cycle."""
        self._advance(t_s)
        all_valid = True
        for tracker in self._trackers.values():  # each tracker's validity after its timeout
            self._update_timeout(tracker, t_s)
            all_valid = all_valid and tracker.valid
        if all_valid:
            self._good_checks = min(self._good_checks + 1, self._settings.recovery_checks)
        else:
            self._good_checks = 0
        self._all_valid = self._good_checks >= self._settings.recovery_checks
        return self._all_valid

    @property
    def all_valid(self) -> bool:
        """Aggregate validity as of the last :meth:`check` (with recovery hysteresis)."""
        return self._all_valid

    def is_valid(self, frame_type: type) -> bool:
        """Validity of one message as of the last call (no hysteresis beyond its score)."""
        return self._tracker(frame_type).valid

    def latest(self, frame_type: type) -> Frame | None:
        """The newest frame of a message that passed every check (check validity separately)."""
        return self._tracker(frame_type).latest

    def health(self, frame_type: type) -> MessageHealth:
        """Snapshot of one watched message."""
        tracker = self._tracker(frame_type)
        return MessageHealth(
            name=tracker.spec.name, valid=tracker.valid, healthy=tracker.healthy,
            timed_out=tracker.timed_out, failure_score=tracker.failure_score,
            period_s=tracker.period_s, timeout_s=tracker.timeout_s,
            last_accepted_t_s=tracker.last_accepted_t_s, counts=ReceiveCounts(**tracker.counts),
        )

    def counts(self, frame_type: type | None = None) -> ReceiveCounts:
        """Counts of one message, or (``None``) totals incl. unknown and ignored identifiers."""
        if frame_type is not None:
            return ReceiveCounts(**self._tracker(frame_type).counts)
        total = ReceiveCounts(unknown_id=self._unknown_id, ignored=self._ignored)
        for tracker in self._trackers.values():
            total = total + ReceiveCounts(**tracker.counts)
        return total

    def diagnostics_frame(self) -> ReceiveDiagnosticsFrame:
        """The totals as the ReceiveDiagnostics frame to send."""
        return self.counts().diagnostics_frame()

    def _tracker(self, frame_type: type) -> _Tracker:
        try:
            return self._trackers[frame_type]
        except KeyError:
            raise ValueError(f"{frame_type.__name__} is not watched by this monitor") from None

    def _advance(self, t_s: float) -> None:
        if self._now_s is not None and t_s < self._now_s:
            raise ValueError(f"the time may not go backwards ({t_s} s after {self._now_s} s)")
        if self._start_t_s is None:
            self._start_t_s = t_s
        self._now_s = t_s

    def _update_timeout(self, tracker: _Tracker, t_s: float) -> None:
        if tracker.timeout_s is None or tracker.timed_out:
            return
        reference = tracker.last_accepted_t_s
        if reference is None:
            reference = self._start_t_s
        assert reference is not None
        if t_s - reference > tracker.timeout_s:
            tracker.timed_out = True
            tracker.reference_counter = None
            tracker.add("timeout")

    def _reject(self, tracker: _Tracker, kind: str) -> Frame | None:
        tracker.add(kind)
        self._score_up(tracker)
        return None

    def _score_up(self, tracker: _Tracker) -> None:
        limit = self._settings.failure_score_limit
        tracker.failure_score = min(limit, tracker.failure_score + 1)
        if tracker.failure_score >= limit:
            tracker.healthy = False

    def _score_down(self, tracker: _Tracker) -> None:
        tracker.failure_score = max(0, tracker.failure_score - 1)
        if tracker.failure_score == 0:
            tracker.healthy = True
