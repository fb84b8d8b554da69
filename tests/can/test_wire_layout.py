"""The wire layout the code was built for: equal to the DBC's, and a differing DBC is refused."""

from __future__ import annotations

import re
from pathlib import Path

import cantools
import pytest

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import ControllerLayoutFrame, CornerLayoutFrame
from pneusus_hil.can.wire_layout import (
    expected_layout,
    fingerprint,
    first_difference,
    layout_of,
)
from pneusus_hil.errors import ConfigError
from tests.cli.conftest import run_in_process

REPOSITORY = Path(__file__).resolve().parents[2]
DBC = REPOSITORY / "dbc" / "pneusus.dbc"


def test_the_expected_layout_is_the_dbc_of_the_repository() -> None:
    """After a DBC change: python -m pneusus_hil.can.wire_layout --write"""
    database = cantools.database.load_file(DBC, database_format="dbc", strict=True)
    assert layout_of(database) == expected_layout()
    codec = Codec.from_dbc(DBC)
    assert codec.fingerprint == fingerprint(expected_layout())
    assert 0 <= codec.fingerprint < 2**32


@pytest.mark.parametrize(("old", "new", "named"), [
    (" SG_ SensorBodyHeight : 16|16@1- (0.00001,0)", " SG_ SensorBodyHeight : 16|12@1- (0.00001,0)",
     "message CornerSensor: signal SensorBodyHeight: length is 12, built for 16"),
    (" SG_ SensorBellowPressure : 48|16@1+ (24,-204000)",
     " SG_ SensorBellowPressure : 48|16@1+ (10,-204000)",
     "message CornerSensor: signal SensorBellowPressure: scale is 10, built for 24"),
    ("BO_ 272 ValveCommand: 8 Controller", "BO_ 274 ValveCommand: 8 Controller",
     "message ValveCommand: frame_id is 0x112, built for 0x110"),
])
def test_a_dbc_whose_layout_differs_is_refused_naming_the_difference(
        tmp_path: Path, old: str, new: str, named: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    text = DBC.read_text()
    assert old in text
    changed = tmp_path / "changed.dbc"
    if old.startswith("BO_"):  # an identifier is named by every line about its message
        changed.write_text(re.sub(r"\b272\b", "274", text))
    else:
        changed.write_text(text.replace(old, new))
    with pytest.raises(ConfigError) as error:
        Codec.from_dbc(changed)
    assert named in str(error.value) and str(changed) in str(error.value)
    assert Codec.from_dbc(changed, check_layout=False).fingerprint != Codec.from_dbc().fingerprint
    config = tmp_path / "daemon.toml"
    config.write_text(f'[bus]\ninterface = "virtual"\n[daemon]\ndbc = "{changed}"\n')
    result = run_in_process(capsys, "run", "--config", str(config), "--duration-s", "0.1")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and named in result.stderr


def test_first_difference_names_missing_and_unknown_parts() -> None:
    layout = expected_layout()
    fewer = {name: value for name, value in layout.items() if name != "ControllerStatus"}
    assert first_difference(layout, fewer) == "message ControllerStatus is missing"
    assert first_difference(fewer, layout) == (
        "message ControllerStatus is not one pneusus-hil knows")
    assert first_difference(layout, layout) is None


def test_the_layout_frames_round_trip() -> None:
    codec = Codec.from_dbc()
    for frame in (ControllerLayoutFrame(codec.fingerprint, counter=3),
                  CornerLayoutFrame(0xFFFFFFFF, counter=4)):
        spec = codec.spec(type(frame))
        assert codec.decode(spec.arbitration_id, codec.encode(frame)) == frame


def test_a_corner_with_another_layout_never_gets_the_daemon_active() -> None:
    from pneusus_hil.can.codec import FramePacker
    from pneusus_hil.can.frames import DaemonState, SensorFrame
    from pneusus_hil.daemon.core import CoreSettings, DaemonCore

    codec = Codec.from_dbc()
    states = {}
    for peer in (codec.fingerprint, codec.fingerprint ^ 1):
        core = DaemonCore(CoreSettings(rate_hz=500.0), codec)
        packer = FramePacker(codec)
        first = core.iterate(0.0, packer.pack(CornerLayoutFrame(peer)))
        seen, layouts = set(), [f for f in first if isinstance(f, ControllerLayoutFrame)]
        for k in range(600):  # 1.2 s: the layout frame goes out at 0 s and 1 s
            out = core.iterate(k * 0.002, packer.pack(SensorFrame(0.0, 0.0, 0.0)))
            seen |= {frame.daemon_state for frame in out if hasattr(frame, "daemon_state")}
            layouts += [frame for frame in out if isinstance(frame, ControllerLayoutFrame)]
        states[peer == codec.fingerprint] = seen
        assert [frame.fingerprint for frame in layouts] == [codec.fingerprint] * 2
    assert DaemonState.ACTIVE in states[True]
    assert DaemonState.ACTIVE not in states[False]


def test_the_emulator_ends_a_run_with_a_controller_of_another_layout() -> None:
    import can

    from plant_emulator.core import EmulatorCore
    from plant_emulator.service import ServiceSettings, run_lockstep
    from pneusus_hil.can.codec import FramePacker
    from pneusus_hil.sim.scenario import paper_scenario

    codec = Codec.from_dbc()
    bus = can.Bus(interface="virtual", channel="layout-mismatch")
    peer = can.Bus(interface="virtual", channel="layout-mismatch")
    try:
        peer.send(FramePacker(codec).pack(ControllerLayoutFrame(codec.fingerprint ^ 0xFF)))
        core = EmulatorCore(paper_scenario(), 0.002, codec, duration_s=0.1)
        report = run_lockstep(core, bus, ServiceSettings(command_timeout_s=0.01,
                                                         preroll_timeout_s=0.05))
    finally:
        bus.shutdown()
        peer.shutdown()
    assert report.peer_fingerprint == codec.fingerprint ^ 0xFF
    assert core.index <= 1
