"""Typed frames of the pneusus CAN matrix, in SI units; no DBC names here (those live in the codec).

Every frame is a frozen dataclass. Frames protected by E2E Profile 2 carry their ``counter``
(0..15): decoding fills it in, encoding writes it (a :class:`~pneusus_hil.can.codec.FramePacker`
manages it per message on the sending side).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

COUNT_FIELD_MAX = 255
"""Largest value of the 8-bit saturating counters in status and diagnostics frames."""

SWITCH_COUNT_MODULO = 256
"""The switch count of the adaptation frame wraps at this value (8 bits)."""


class ControllerSelection(enum.IntEnum):
    """Controllers the daemon can run; the names are the configuration names."""

    PASSIVE = 0
    BACKSTEPPING = 1
    CFC = 2
    PPF = 3
    PROPOSED = 4
    PROPOSED_PAPER_LITERAL = 5
    SKYHOOK = 6
    LQR = 7
    PROPOSED_ROAD = 8

    @property
    def config_name(self) -> str:
        """The name used in configuration files and on the command line (``"proposed"``)."""
        return self.name.lower()

    @classmethod
    def from_config_name(cls, name: str) -> ControllerSelection:
        """The member for a configuration name; ``ValueError`` naming the allowed ones."""
        for member in cls:
            if member.config_name == name:
                return member
        allowed = ", ".join(member.config_name for member in cls)
        raise ValueError(f"unknown controller {name!r}; known: {allowed}")


class DaemonState(enum.IntEnum):
    """States of the controller daemon."""

    INIT = 0
    STANDBY = 1
    ACTIVE = 2
    SAFE = 3


class FaultFlag(enum.IntFlag):
    """Fault bits of the controller status frame (bit i of byte 2)."""

    NONE = 0
    SENSOR_TIMEOUT = 1 << 0
    SENSOR_INVALID = 1 << 1
    REQUEST_TIMEOUT = 1 << 2
    LOOP_OVERRUN = 1 << 3
    NON_FINITE = 1 << 4
    VALVE_SATURATED = 1 << 5
    MEASUREMENT_RANGE = 1 << 6
    INTERNAL = 1 << 7


@dataclass(frozen=True)
class SensorFrame:
    """One corner sample: heights are deviations from static equilibrium, positive up."""

    body_height_m: float
    wheel_height_m: float
    bellow_pressure_pa: float
    """Bellow pressure deviation from the static pressure in Pa (may be negative)."""
    counter: int = 0


@dataclass(frozen=True)
class ValveCommandFrame:
    """The valve command of one control period."""

    valve_voltage_v: float
    controller: ControllerSelection
    daemon_state: DaemonState
    sensor_counter: int = 0
    """E2E counter of the sensor frame the command was computed from (0..15)."""
    counter: int = 0


@dataclass(frozen=True)
class SupervisorRequest:
    """Enable/disable and controller selection from the supervisor.

    ``freshness_value`` and ``authenticator`` are the raw SecOC fields (8-bit truncated
    freshness value, 32-bit truncated MAC), filled in by
    :class:`~pneusus_hil.can.secoc.RequestSender`.

    ``controller`` is a :class:`ControllerSelection`; only a receiver that decodes with
    ``allow_undefined_choices`` (the daemon, so that it authenticates a request before it
    refuses it) can get the raw code (an ``int``) of a controller the DBC does not define.
    """

    enable_requested: bool
    controller: ControllerSelection | int
    counter: int = 0
    freshness_value: int = 0
    authenticator: int = 0


@dataclass(frozen=True)
class StatusFrame:
    """Controller status (every 20 ms)."""

    daemon_state: DaemonState
    fault_flags: FaultFlag
    tracking_error_m: float
    ppf_bound_m: float
    overrun_count: int
    """Control period overruns since start; saturate with :func:`saturate_count` (0..255)."""
    counter: int = 0


@dataclass(frozen=True)
class AdaptationFrame:
    """Adaptive controller internals and the controller in use (every 20 ms)."""

    nussbaum_gain: float
    """The Nussbaum argument zeta of N(zeta) = zeta^2 cos(zeta) (dimensionless)."""
    theta: float
    """The adaptive parameter estimate (dimensionless)."""
    controller: ControllerSelection = ControllerSelection.PASSIVE
    """The controller that ran the latest control period: acknowledges a switch."""
    switch_count: int = 0
    """Controller switches since start, modulo 256 (:data:`SWITCH_COUNT_MODULO`)."""
    counter: int = 0


@dataclass(frozen=True)
class ReceiveDiagnosticsFrame:
    """Receive failure counts of the daemon (every 100 ms), each saturating at 255."""

    timeout_count: int
    crc_failure_count: int
    length_failure_count: int
    repeated_count: int
    skipped_count: int
    sequence_failure_count: int
    range_failure_count: int
    unknown_id_count: int

    @classmethod
    def from_totals(
        cls,
        *,
        timeout: int,
        crc: int,
        length: int,
        repeated: int,
        skipped: int,
        sequence: int,
        out_of_range: int,
        unknown_id: int,
    ) -> ReceiveDiagnosticsFrame:
        """Build the frame from cumulative totals, saturating each at 255."""
        return cls(
            timeout_count=saturate_count(timeout),
            crc_failure_count=saturate_count(crc),
            length_failure_count=saturate_count(length),
            repeated_count=saturate_count(repeated),
            skipped_count=saturate_count(skipped),
            sequence_failure_count=saturate_count(sequence),
            range_failure_count=saturate_count(out_of_range),
            unknown_id_count=saturate_count(unknown_id),
        )


@dataclass(frozen=True)
class AuthenticationDiagnosticsFrame:
    """Rejected supervisor requests and sensor authentication frames (every 100 ms), each
    count since start saturating at 255."""

    request_forged_count: int
    """Requests whose MAC matched no acceptable freshness value."""
    request_stale_count: int
    """Authentic requests that were not fresh (replayed or delayed)."""
    request_unknown_controller_count: int
    """Authentic, fresh requests that named a controller the daemon does not define or may
    not switch to (refused, nothing changed)."""
    request_unauthenticated_count: int
    """Requests received while no key is configured."""
    request_unpersisted_count: int
    """Authentic, fresh requests refused because their freshness could not be stored."""
    sensor_rejected_count: int
    """SensorAuthentication frames rejected as forged, stale or unpersisted."""
    counter: int = 0

    @classmethod
    def from_totals(cls, *, forged: int, stale: int, unknown_controller: int,
                    unauthenticated: int, unpersisted: int,
                    sensor_rejected: int) -> AuthenticationDiagnosticsFrame:
        """Build the frame from cumulative totals, saturating each at 255."""
        return cls(
            request_forged_count=saturate_count(forged),
            request_stale_count=saturate_count(stale),
            request_unknown_controller_count=saturate_count(unknown_controller),
            request_unauthenticated_count=saturate_count(unauthenticated),
            request_unpersisted_count=saturate_count(unpersisted),
            sensor_rejected_count=saturate_count(sensor_rejected),
        )


@dataclass(frozen=True)
class ControllerLayoutFrame:
    """The daemon's wire-layout fingerprint (:mod:`pneusus_hil.can.wire_layout`), every 1 s."""

    fingerprint: int
    counter: int = 0


@dataclass(frozen=True)
class CornerLayoutFrame:
    """The corner's (the emulator's) wire-layout fingerprint, every 1 s."""

    fingerprint: int
    counter: int = 0


@dataclass(frozen=True)
class SensorAuthenticationFrame:
    """SecOC authentication of the CornerSensor frame sent just before it (optional).

    Layout and freshness: :mod:`pneusus_hil.can.secoc` (frame streams).
    """

    freshness_value: int
    """The 32 least significant bits of the 64-bit freshness value."""
    authenticator: int
    """The CMAC-AES-128 truncated to 32 bits, as the value of the Intel signal (first CMAC
    byte in byte 4)."""


@dataclass(frozen=True)
class CommandAuthenticationFrame:
    """SecOC authentication of the ValveCommand frame sent just before it (optional).

    Layout and freshness: :mod:`pneusus_hil.can.secoc` (frame streams).
    """

    freshness_value: int
    """The 32 least significant bits of the 64-bit freshness value."""
    authenticator: int
    """The CMAC-AES-128 truncated to 32 bits (first CMAC byte in byte 4)."""


AuthenticationFrame = SensorAuthenticationFrame | CommandAuthenticationFrame
"""An authentication frame of one of the two secured streams."""

Frame = (
    SensorFrame
    | ValveCommandFrame
    | SupervisorRequest
    | StatusFrame
    | AdaptationFrame
    | ReceiveDiagnosticsFrame
    | AuthenticationDiagnosticsFrame
    | ControllerLayoutFrame
    | CornerLayoutFrame
    | SensorAuthenticationFrame
    | CommandAuthenticationFrame
)
"""Any frame of the pneusus CAN matrix."""

FRAME_TYPES: tuple[type, ...] = (
    SensorFrame,
    ValveCommandFrame,
    SupervisorRequest,
    StatusFrame,
    AdaptationFrame,
    ReceiveDiagnosticsFrame,
    SensorAuthenticationFrame,
    CommandAuthenticationFrame,
    AuthenticationDiagnosticsFrame,
)


def saturate_count(count: int, limit: int = COUNT_FIELD_MAX) -> int:
    """Clamp a non-negative count to ``limit`` (the 8-bit count fields saturate at 255)."""
    if count < 0:
        raise ValueError(f"a count may not be negative, got {count}")
    return min(int(count), limit)
