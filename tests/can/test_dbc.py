"""The DBC itself: loads strictly in cantools and in canmatrix, is complete and documented."""

from __future__ import annotations

import subprocess
from pathlib import Path

import canmatrix.formats
import cantools
import pytest

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import (
    CommandAuthenticationFrame,
    ControllerSelection,
    SensorAuthenticationFrame,
    SensorFrame,
    ValveCommandFrame,
)

EXPECTED_FRAMES = {
    "CornerSensor": 0x100,
    "ValveCommand": 0x110,
    "SupervisorRequest": 0x180,
    "ControllerStatus": 0x300,
    "ControllerAdaptation": 0x310,
    "ReceiveDiagnostics": 0x320,
    "AuthDiagnostics": 0x321,
    "ControllerWireLayout": 0x330,
    "CornerWireLayout": 0x331,
    "SensorAuthentication": 0x101,
    "CommandAuthentication": 0x111,
}
ENUM_SIGNALS = {
    "CommandDaemonState", "CommandController", "RequestEnable", "RequestController",
    "StatusDaemonState", "AdaptationController",
}


@pytest.fixture(scope="module")
def database(dbc_path: Path) -> cantools.database.can.Database:
    return cantools.database.load_file(dbc_path, strict=True)


def test_loads_in_cantools_strict_mode_with_every_frame(database) -> None:
    assert {m.name: m.frame_id for m in database.messages} == EXPECTED_FRAMES
    for message in database.messages:
        assert message.length == 8 and not message.is_extended_frame and not message.is_fd


def test_loads_with_canmatrix_without_errors(dbc_path: Path) -> None:
    matrices = canmatrix.formats.loadp(str(dbc_path))
    matrix = matrices[""]
    assert matrix.load_errors == []
    assert {f.name: f.arbitration_id.id for f in matrix.frames} == EXPECTED_FRAMES
    for frame in matrix.frames:
        assert frame.size == 8
        assert frame.comment


def test_cantools_dump_lists_every_frame(dbc_path: Path, cantools_command: str) -> None:
    result = subprocess.run([cantools_command, "dump", str(dbc_path)], capture_output=True,
                            text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    for name, frame_id in EXPECTED_FRAMES.items():
        assert f"Name:           {name}" in result.stdout
        assert f"Id:             0x{frame_id:x}" in result.stdout


def test_every_message_and_signal_has_a_comment_range_and_periodic_frames_a_cycle(database) -> None:
    for message in database.messages:
        assert message.comment, message.name
        assert message.cycle_time and message.cycle_time > 0, message.name
        for signal in message.signals:
            assert signal.comment, signal.name
            assert signal.minimum is not None and signal.maximum is not None, signal.name
            assert signal.minimum < signal.maximum, signal.name


def test_physical_signals_state_unit_and_resolution(database) -> None:
    units = {"m": "mm", "Pa": "Pa", "V": "mV"}
    for message in database.messages:
        for signal in message.signals:
            if signal.unit:
                assert "Resolution" in signal.comment, signal.name
                assert units[signal.unit] in signal.comment, signal.name


def test_enum_signals_have_value_tables(database) -> None:
    for message in database.messages:
        for signal in message.signals:
            assert (signal.choices is not None) == (signal.name in ENUM_SIGNALS), signal.name
    for message, signal in (("ValveCommand", "CommandController"),
                            ("SupervisorRequest", "RequestController"),
                            ("ControllerAdaptation", "AdaptationController")):
        choices = database.get_message_by_name(message).get_signal_by_name(signal).choices
        assert [str(choices[value]) for value in sorted(choices)] == [
            "passive", "backstepping", "cfc", "ppf", "proposed", "proposed_paper_literal",
            "skyhook", "lqr", "proposed_road"], signal
        assert {value: str(name) for value, name in choices.items()} == {
            member.value: member.config_name for member in ControllerSelection}, signal


def test_e2e_layout_and_unique_data_ids(codec: Codec) -> None:
    seen: set[int] = set()
    protected = [spec for spec in codec.specs if spec.e2e is not None]
    assert [spec.name for spec in protected] == [
        "CornerSensor", "ValveCommand", "SupervisorRequest", "ControllerStatus",
        "ControllerAdaptation", "AuthDiagnostics", "ControllerWireLayout", "CornerWireLayout"]
    k = {"CornerSensor": 1, "ValveCommand": 2, "SupervisorRequest": 3, "ControllerStatus": 4,
         "ControllerAdaptation": 5, "ControllerWireLayout": 6, "CornerWireLayout": 7,
         "AuthDiagnostics": 8}  # the DBC comment's Data ID scheme
    for spec in protected:
        index = k[spec.name]
        assert spec.e2e is not None
        assert spec.e2e.data_id_list == tuple(range(16 * index, 16 * index + 16))
        assert not seen & set(spec.e2e.data_id_list)
        seen |= set(spec.e2e.data_id_list)


CONTROL_FRAMES = (SensorFrame, SensorAuthenticationFrame, ValveCommandFrame,
                  CommandAuthenticationFrame)


def test_control_relevant_frames_are_high_priority_and_at_the_control_rate(codec: Codec) -> None:
    control = [codec.spec(frame_type) for frame_type in CONTROL_FRAMES]
    others = [s for s in codec.specs if s.frame_type not in CONTROL_FRAMES]
    assert max(s.arbitration_id for s in control) < min(s.arbitration_id for s in others)
    assert all(s.follows_control_rate and s.cycle_time_s == 0.002 for s in control)
    assert not any(s.follows_control_rate for s in others)


def test_each_authentication_frame_follows_its_data_frame_in_priority(codec: Codec) -> None:
    """On a real bus a node queues data and MAC frame together; the lower identifier (the data
    frame) wins arbitration, so the MAC frame arrives after it, before the next stream's."""
    secured = {spec.authenticates: spec for spec in codec.specs if spec.authenticates}
    assert set(secured) == {SensorFrame, ValveCommandFrame}
    for data_type, authentication in secured.items():
        data = codec.spec(data_type)
        assert authentication.arbitration_id == data.arbitration_id + 1
        assert authentication.senders == data.senders
        assert authentication.e2e is None  # the MAC protects it
    assert codec.spec(SensorAuthenticationFrame).authenticates is SensorFrame
    assert codec.spec(CommandAuthenticationFrame).authenticates is ValveCommandFrame


def test_a_broken_dbc_is_a_config_error(tmp_path: Path) -> None:
    broken = tmp_path / "broken.dbc"
    broken.write_text('VERSION ""\nBO_ 256 CornerSensor: 8 Corner\n SG_ X : 0|99@1+ (1,0)\n')
    with pytest.raises(ValueError, match=r"broken\.dbc"):
        Codec.from_dbc(broken)
    with pytest.raises(ValueError, match="no such file"):
        Codec.from_dbc(tmp_path / "missing.dbc")
