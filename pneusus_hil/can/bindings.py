"""Which DBC message and signal each field of the typed frames is bound to.

With the codec (:mod:`pneusus_hil.can.codec`, which re-exports :class:`MessageSpec`) this is the
only code that knows DBC message and signal names: one binding per message, naming its E2E CRC
and counter signals (none for an unprotected message) and, per dataclass field of
:mod:`pneusus_hil.can.frames`, its signal and how its value is carried (a number, an integer,
an enum, a bool, or one bit of the fault flags). :func:`_spec_of` reads the rest of what the
bus layers need from the DBC attributes (E2E profile, cycle time, control-rate frames) into a
:class:`MessageSpec`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from cantools.database.can import Message as DbcMessage

from pneusus_hil.can import e2e
from pneusus_hil.can.frames import (
    AdaptationFrame,
    AuthenticationDiagnosticsFrame,
    CommandAuthenticationFrame,
    ControllerLayoutFrame,
    ControllerSelection,
    CornerLayoutFrame,
    DaemonState,
    FaultFlag,
    ReceiveDiagnosticsFrame,
    SensorAuthenticationFrame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.errors import ConfigError


@dataclass(frozen=True)
class MessageSpec:
    """What the bus layers need to know about one DBC message, without its signal names."""

    name: str
    frame_type: type
    arbitration_id: int
    is_extended_id: bool
    length_bytes: int
    cycle_time_s: float | None
    """``GenMsgCycleTime`` in seconds; ``None`` for event-driven frames."""
    follows_control_rate: bool
    """Sent once per control period (``ControlRateFrame = Yes``); the DBC period is the default."""
    e2e: e2e.Profile2 | None
    senders: tuple[str, ...]
    authenticates: type | None = None
    """For an optional SecOC authentication frame: the frame type it authenticates (it is
    sent right after that frame, at the same rate); ``None`` for every other frame."""


@dataclass(frozen=True)
class _Field:
    """One dataclass field bound to one DBC signal."""

    field: str
    signal: str
    kind: str  # "number", "integer", "enum", "bool" or "flag"
    enum_type: type[enum.IntEnum] | None = None
    flag: FaultFlag = FaultFlag.NONE
    unit: str = ""


@dataclass(frozen=True)
class _Binding:
    message: str
    frame_type: type
    crc_signal: str | None
    counter_signal: str | None
    fields: tuple[_Field, ...]
    authenticates: type | None = None


_FAULT_SIGNALS: tuple[tuple[str, FaultFlag], ...] = (
    ("StatusFaultSensorTimeout", FaultFlag.SENSOR_TIMEOUT),
    ("StatusFaultSensorInvalid", FaultFlag.SENSOR_INVALID),
    ("StatusFaultRequestTimeout", FaultFlag.REQUEST_TIMEOUT),
    ("StatusFaultLoopOverrun", FaultFlag.LOOP_OVERRUN),
    ("StatusFaultNonFinite", FaultFlag.NON_FINITE),
    ("StatusFaultValveSaturated", FaultFlag.VALVE_SATURATED),
    ("StatusFaultMeasurementRange", FaultFlag.MEASUREMENT_RANGE),
    ("StatusFaultInternal", FaultFlag.INTERNAL),
)

_BINDINGS: tuple[_Binding, ...] = (
    _Binding("CornerSensor", SensorFrame, "SensorCrc", "SensorCounter", (
        _Field("body_height_m", "SensorBodyHeight", "number", unit="m"),
        _Field("wheel_height_m", "SensorWheelHeight", "number", unit="m"),
        _Field("bellow_pressure_pa", "SensorBellowPressure", "number", unit="Pa"),
    )),
    _Binding("ValveCommand", ValveCommandFrame, "CommandCrc", "CommandCounter", (
        _Field("valve_voltage_v", "CommandValveVoltage", "number", unit="V"),
        _Field("controller", "CommandController", "enum", ControllerSelection),
        _Field("daemon_state", "CommandDaemonState", "enum", DaemonState),
        _Field("sensor_counter", "CommandSensorCounter", "integer"),
    )),
    _Binding("SupervisorRequest", SupervisorRequest, "RequestCrc", "RequestCounter", (
        _Field("enable_requested", "RequestEnable", "bool"),
        _Field("controller", "RequestController", "enum", ControllerSelection),
        _Field("freshness_value", "RequestFreshnessValue", "integer"),
        _Field("authenticator", "RequestAuthenticator", "integer"),
    )),
    _Binding("ControllerStatus", StatusFrame, "StatusCrc", "StatusCounter", (
        _Field("daemon_state", "StatusDaemonState", "enum", DaemonState),
        *(_Field("fault_flags", name, "flag", flag=flag) for name, flag in _FAULT_SIGNALS),
        _Field("tracking_error_m", "StatusTrackingError", "number", unit="m"),
        _Field("ppf_bound_m", "StatusPpfBound", "number", unit="m"),
        _Field("overrun_count", "StatusOverrunCount", "integer"),
    )),
    _Binding("ControllerAdaptation", AdaptationFrame, "AdaptationCrc", "AdaptationCounter", (
        _Field("nussbaum_gain", "AdaptationNussbaumGain", "number"),
        _Field("theta", "AdaptationTheta", "number"),
        _Field("controller", "AdaptationController", "enum", ControllerSelection),
        _Field("switch_count", "AdaptationSwitchCount", "integer"),
    )),
    _Binding("ReceiveDiagnostics", ReceiveDiagnosticsFrame, None, None, (
        _Field("timeout_count", "RxDiagTimeoutCount", "integer"),
        _Field("crc_failure_count", "RxDiagCrcFailureCount", "integer"),
        _Field("length_failure_count", "RxDiagLengthFailureCount", "integer"),
        _Field("repeated_count", "RxDiagRepeatedCount", "integer"),
        _Field("skipped_count", "RxDiagSkippedCount", "integer"),
        _Field("sequence_failure_count", "RxDiagSequenceFailureCount", "integer"),
        _Field("range_failure_count", "RxDiagRangeFailureCount", "integer"),
        _Field("unknown_id_count", "RxDiagUnknownIdCount", "integer"),
    )),
    _Binding("AuthDiagnostics", AuthenticationDiagnosticsFrame, "AuthDiagCrc",
             "AuthDiagCounter", (
                 _Field("request_forged_count", "AuthDiagRequestForgedCount", "integer"),
                 _Field("request_stale_count", "AuthDiagRequestStaleCount", "integer"),
                 _Field("request_unknown_controller_count",
                        "AuthDiagRequestUnknownControllerCount", "integer"),
                 _Field("request_unauthenticated_count", "AuthDiagRequestUnauthenticatedCount",
                        "integer"),
                 _Field("request_unpersisted_count", "AuthDiagRequestUnpersistedCount",
                        "integer"),
                 _Field("sensor_rejected_count", "AuthDiagSensorRejectedCount", "integer"),
             )),
    _Binding("ControllerWireLayout", ControllerLayoutFrame, "ControllerLayoutCrc",
             "ControllerLayoutCounter", (
                 _Field("fingerprint", "ControllerLayoutFingerprint", "integer"),
             )),
    _Binding("CornerWireLayout", CornerLayoutFrame, "CornerLayoutCrc", "CornerLayoutCounter", (
        _Field("fingerprint", "CornerLayoutFingerprint", "integer"),
    )),
    _Binding("SensorAuthentication", SensorAuthenticationFrame, None, None, (
        _Field("freshness_value", "SensorAuthFreshnessValue", "integer"),
        _Field("authenticator", "SensorAuthAuthenticator", "integer"),
    ), authenticates=SensorFrame),
    _Binding("CommandAuthentication", CommandAuthenticationFrame, None, None, (
        _Field("freshness_value", "CommandAuthFreshnessValue", "integer"),
        _Field("authenticator", "CommandAuthAuthenticator", "integer"),
    ), authenticates=ValveCommandFrame),
)


def _spec_of(message: DbcMessage, binding: _Binding, source: str) -> MessageSpec:
    attributes = message.dbc.attributes if message.dbc is not None else {}
    profile_name = attributes["E2EProfile"].value if "E2EProfile" in attributes else "None"
    protection: e2e.Profile2 | None = None
    if profile_name == "Profile2":
        try:
            protection = e2e.Profile2.from_text(str(attributes["E2EDataIDList"].value))
        except (KeyError, e2e.E2eConfigurationError) as error:
            raise ConfigError("dbc", source, f"{message.name}: E2EDataIDList: {error}") from None
    elif profile_name != "None":
        raise ConfigError("dbc", source, f"{message.name}: unknown E2EProfile {profile_name!r}")
    if (protection is None) != (binding.counter_signal is None):
        raise ConfigError("dbc", source, f"{message.name}: E2E attributes do not match signals")
    control_rate = attributes["ControlRateFrame"].value if "ControlRateFrame" in attributes else 0
    cycle_ms = message.cycle_time
    return MessageSpec(
        name=message.name,
        frame_type=binding.frame_type,
        arbitration_id=message.frame_id,
        is_extended_id=message.is_extended_frame,
        length_bytes=message.length,
        cycle_time_s=None if not cycle_ms else cycle_ms / 1000.0,
        follows_control_rate=control_rate in (1, "Yes"),
        e2e=protection,
        senders=tuple(message.senders),
        authenticates=binding.authenticates,
    )
