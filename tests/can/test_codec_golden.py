"""Codec golden tests: signal values -> exact wire bytes -> values, for every frame of the DBC.

The expected bytes were checked field by field by hand (Intel byte order, signed fields in two's
complement, E2E CRC from cantools) and are cross-checked here against canmatrix, a DBC reader
independent of cantools.
"""

from __future__ import annotations

import dataclasses
import math

import canmatrix
import canmatrix.formats
import cantools
import pytest

from pneusus_hil.can.codec import Codec, FramePacker, SignalRangeError
from pneusus_hil.can.frames import (
    FRAME_TYPES,
    AdaptationFrame,
    AuthenticationDiagnosticsFrame,
    CommandAuthenticationFrame,
    ControllerSelection,
    DaemonState,
    FaultFlag,
    ReceiveDiagnosticsFrame,
    SensorAuthenticationFrame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)

C, D, F = ControllerSelection, DaemonState, FaultFlag

GOLDEN = [
    (SensorFrame(0.0, 0.0, 0.0, counter=1), "50 01 00 00 00 00 34 21"),
    (SensorFrame(0.01234, -0.05, 123456.0, counter=3), "30 03 D2 04 78 EC 4C 35"),
    (SensorFrame(0.2, -0.2, 1368000.0, counter=15), "B8 0F 20 4E E0 B1 DC FF"),
    (SensorFrame(-0.2, 0.2, -204000.0, counter=0), "D5 00 E0 B1 20 4E 00 00"),
    (ValveCommandFrame(0.0, C.PASSIVE, D.INIT, 0, counter=1), "19 01 00 00 00 00 00 00"),
    (ValveCommandFrame(2.5, C.PROPOSED, D.ACTIVE, 7, counter=5), "EA 25 C4 09 74 00 00 00"),
    (ValveCommandFrame(-10.0, C.PROPOSED_PAPER_LITERAL, D.SAFE, 15, counter=15),
     "7F 3F F0 D8 F5 00 00 00"),
    (ValveCommandFrame(10.0, C.CFC, D.STANDBY, 9, counter=0), "A6 10 10 27 92 00 00 00"),
    (SupervisorRequest(False, C.PASSIVE, counter=1), "B7 01 00 00 00 00 00 00"),
    (SupervisorRequest(True, C.PROPOSED, counter=2), "69 12 04 00 00 00 00 00"),
    (SupervisorRequest(True, C.BACKSTEPPING, counter=9, freshness_value=0xA5,
                       authenticator=0xDEADBEEF), "84 19 01 A5 EF BE AD DE"),
    (StatusFrame(D.INIT, F.NONE, 0.0, 0.0, 0, counter=1), "8C 01 00 00 00 00 00 00"),
    (StatusFrame(D.ACTIVE, F.VALVE_SATURATED, -0.00123, 0.05, 3, counter=4),
     "CB 24 20 85 FF 88 13 03"),
    (StatusFrame(D.SAFE, F.SENSOR_TIMEOUT | F.SENSOR_INVALID | F.INTERNAL, 0.2, 0.1, 255,
                 counter=15), "24 3F 83 20 4E 10 27 FF"),
    (AdaptationFrame(0.0, 0.0, counter=1), "22 01 00 00 00 00 00 00"),
    (AdaptationFrame(-12.346, 0.5, counter=6), "D0 06 E3 E7 A8 61 00 00"),
    (AdaptationFrame(64.0, 1.0, counter=15), "09 0F 00 7D 50 C3 00 00"),
    (AdaptationFrame(-64.0, 0.00002, counter=0), "42 00 00 83 01 00 00 00"),
    # the controller in bits 12..15 (high nibble of byte 1), the switch count in byte 6
    (AdaptationFrame(0.0, 0.0, C.CFC, 3, counter=1), "5B 21 00 00 00 00 03 00"),
    (AdaptationFrame(-12.346, 0.5, C.PROPOSED_ROAD, 255, counter=6), "3A 86 E3 E7 A8 61 FF 00"),
    (ReceiveDiagnosticsFrame(0, 0, 0, 0, 0, 0, 0, 0), "00 00 00 00 00 00 00 00"),
    (ReceiveDiagnosticsFrame(1, 2, 3, 4, 5, 6, 7, 8), "01 02 03 04 05 06 07 08"),
    (ReceiveDiagnosticsFrame(255, 0, 255, 0, 255, 0, 255, 0), "FF 00 FF 00 FF 00 FF 00"),
    (AuthenticationDiagnosticsFrame(0, 0, 0, 0, 0, 0, counter=1), "89 01 00 00 00 00 00 00"),
    (AuthenticationDiagnosticsFrame(1, 2, 3, 4, 5, 6, counter=1), "99 01 01 02 03 04 05 06"),
    (AuthenticationDiagnosticsFrame(255, 0, 255, 0, 255, 0, counter=15),
     "54 0F FF 00 FF 00 FF 00"),
    (SensorAuthenticationFrame(0x04030201, 0xDEADBEEF), "01 02 03 04 EF BE AD DE"),
    (SensorAuthenticationFrame(0, 0), "00 00 00 00 00 00 00 00"),
    (CommandAuthenticationFrame(0xFFFFFFFF, 0x00000001), "FF FF FF FF 01 00 00 00"),
]


def assert_same_frame(actual: object, expected: object) -> None:
    """Equal fields; floats equal up to the last bits of the raw * scale product."""
    assert type(actual) is type(expected)
    for field in dataclasses.fields(expected):  # type: ignore[arg-type]
        got, want = getattr(actual, field.name), getattr(expected, field.name)
        if isinstance(want, float):
            assert got == pytest.approx(want, rel=0, abs=1e-12), field.name
        else:
            assert got == want, field.name
            assert type(got) is type(want), field.name


def test_every_frame_type_has_golden_vectors() -> None:
    assert {type(frame) for frame, _ in GOLDEN} == set(FRAME_TYPES)


@pytest.mark.parametrize(("frame", "wire_hex"), GOLDEN, ids=lambda value: str(value)[:40])
def test_golden_encode(codec: Codec, frame: object, wire_hex: str) -> None:
    assert codec.encode(frame).hex(" ").upper() == wire_hex  # type: ignore[arg-type]


@pytest.mark.parametrize(("frame", "wire_hex"), GOLDEN, ids=lambda value: str(value)[:40])
def test_golden_decode(codec: Codec, frame: object, wire_hex: str) -> None:
    spec = codec.spec(type(frame))
    assert_same_frame(codec.decode(spec.arbitration_id, bytes.fromhex(wire_hex)), frame)


@pytest.mark.parametrize(("frame", "wire_hex"), GOLDEN, ids=lambda value: str(value)[:40])
def test_golden_bytes_decode_the_same_in_canmatrix_and_cantools(
    dbc_path, codec: Codec, frame: object, wire_hex: str
) -> None:
    data = bytes.fromhex(wire_hex)
    arbitration_id = codec.spec(type(frame)).arbitration_id
    matrix = canmatrix.formats.loadp_flat(str(dbc_path))
    by_canmatrix = {
        name: float(signal.phys_value)
        for name, signal in matrix.frame_by_id(canmatrix.ArbitrationId(arbitration_id))
        .decode(data).items()
    }
    database = cantools.database.load_file(dbc_path, strict=True)
    by_cantools = database.decode_message(arbitration_id, data, decode_choices=False)
    assert by_canmatrix.keys() == by_cantools.keys()
    for name, value in by_cantools.items():
        assert by_canmatrix[name] == pytest.approx(float(value), rel=0, abs=1e-9), name


def test_out_of_range_encode_names_field_signal_bound_and_value(codec: Codec) -> None:
    with pytest.raises(SignalRangeError) as error:
        codec.encode(SensorFrame(0.35, 0.0, 0.0))
    assert str(error.value) == (
        "SensorFrame.body_height_m = 0.35 m is above the maximum 0.32767 m "
        "(DBC signal CornerSensor.SensorBodyHeight)"
    )
    with pytest.raises(SignalRangeError) as error:
        codec.encode(ValveCommandFrame(-10.5, C.PASSIVE, D.INIT))
    assert str(error.value) == (
        "ValveCommandFrame.valve_voltage_v = -10.5 V is below the minimum -10 V "
        "(DBC signal ValveCommand.CommandValveVoltage)"
    )


@pytest.mark.parametrize(("frame", "text"), [
    (SensorFrame(0.0, 0.0, 1368024.0),
     "bellow_pressure_pa = 1368024 Pa is above the maximum 1368000"),
    (SensorFrame(0.0, -0.32768, 0.0),
     "wheel_height_m = -0.32768 m is below the minimum -0.32767 m"),
    (SensorFrame(math.nan, 0.0, 0.0), "body_height_m = nan: must be finite"),
    (SensorFrame(0.0, math.inf, 0.0), "wheel_height_m = inf: must be finite"),
    (SensorFrame(0.0, 0.0, 0.0, counter=16), "counter = 16 is above the maximum 15"),
    (StatusFrame(D.ACTIVE, F.NONE, 0.0, -0.001, 0), "ppf_bound_m = -0.001 m is below the min"),
    (StatusFrame(D.ACTIVE, F.NONE, 0.0, 0.0, 256), "overrun_count = 256 is above the maximum 255"),
    (AdaptationFrame(64.002, 0.0), "nussbaum_gain = 64.002 is above the maximum 64"),
    (AdaptationFrame(0.0, 1.00002), "theta = 1.00002 is above the maximum 1"),
    (AdaptationFrame(0.0, 0.0, 9), "controller = 9: not one of PASSIVE"),
    (AdaptationFrame(0.0, 0.0, C.CFC, 256), "switch_count = 256 is above the maximum 255"),
    (AuthenticationDiagnosticsFrame(0, 0, 256, 0, 0, 0),
     "request_unknown_controller_count = 256 is above the maximum 255"),
    (ValveCommandFrame(0.0, 15, D.INIT), "controller = 15: not one of PASSIVE"),
    (ValveCommandFrame(0.0, C.PPF, 4), "daemon_state = 4: not one of INIT"),
    (SupervisorRequest(1, C.PPF), "enable_requested = 1: must be True or False"),
    (ReceiveDiagnosticsFrame(256, 0, 0, 0, 0, 0, 0, 0), "timeout_count = 256 is above the max"),
    (SensorAuthenticationFrame(2**32, 0), "freshness_value = 4294967296 is above the maximum"),
    (CommandAuthenticationFrame(0, -1), "authenticator = -1 is below the minimum 0"),
])
def test_out_of_range_values_are_rejected(codec: Codec, frame: object, text: str) -> None:
    with pytest.raises(SignalRangeError, match="DBC signal") as error:
        codec.encode(frame)  # type: ignore[arg-type]
    assert text in str(error.value)


def test_received_raw_value_outside_the_dbc_range_is_rejected(codec: Codec) -> None:
    # Raw pressure 0xFFFF decodes to 1368840 Pa, above the 1368000 Pa maximum.
    protection = codec.spec(SensorFrame).e2e
    assert protection is not None
    frame = protection.protect(bytes.fromhex("00 00 00 00 00 00 FF FF"), counter=1)
    with pytest.raises(SignalRangeError,
                       match=r"SensorBellowPressure = 1\.36884e\+06 Pa is outside"):
        codec.decode(0x100, frame)


def test_packer_counts_1_to_15_then_0_per_message(codec: Codec) -> None:
    packer = FramePacker(codec)
    sensor = SensorFrame(0.0, 0.0, 0.0)
    counters = [codec.decode_message(packer.pack(sensor)).counter for _ in range(17)]
    assert counters == [*range(1, 16), 0, 1]
    command = packer.pack(ValveCommandFrame(0.0, C.PASSIVE, D.INIT))
    assert codec.decode_message(command).counter == 1
    assert not command.is_extended_id and command.dlc == 8 and not command.is_fd


def test_resolution_and_limits_are_the_dbc_values(codec: Codec) -> None:
    assert codec.resolution(SensorFrame, "body_height_m") == 1e-5
    assert codec.resolution(SensorFrame, "bellow_pressure_pa") == 24.0
    assert codec.resolution(ValveCommandFrame, "valve_voltage_v") == 0.001
    assert codec.limits(SensorFrame, "bellow_pressure_pa") == (-204000.0, 1368000.0)
    assert codec.limits(StatusFrame, "ppf_bound_m") == (0.0, 0.1)
    with pytest.raises(ValueError, match="no numeric field 'controller'"):
        codec.resolution(ValveCommandFrame, "controller")


def test_quantize_rounds_like_the_wire(codec: Codec) -> None:
    assert codec.quantize(SensorFrame, "body_height_m", 0.0123456) == pytest.approx(0.01235)
    assert codec.quantize(SensorFrame, "bellow_pressure_pa", 1234.0) == 1224.0
    assert codec.quantize(SensorFrame, "bellow_pressure_pa", 296609.0) == 296616.0
    values = codec.quantize_array(ValveCommandFrame, "valve_voltage_v", [0.00049, 0.0015, -9.9996])
    assert values.tolist() == pytest.approx([0.0, 0.002, -10.0])
    with pytest.raises(SignalRangeError, match="above the maximum 10 V"):
        codec.quantize(ValveCommandFrame, "valve_voltage_v", 10.01)
