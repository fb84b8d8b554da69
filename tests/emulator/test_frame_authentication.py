"""The emulator's side of the authenticated streams: command verification in its core, and its
lock-step service against a real daemon core (in a thread) over python-can's virtual bus."""

from __future__ import annotations

import itertools
import random
import threading

import can
import numpy as np
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.frame_security import EmulatorFrameSecurity, open_emulator_streams
from plant_emulator.service import ServiceSettings, run_emulator
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    SensorAuthenticationFrame,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.can.secoc import SecOcKey, StreamSender, StreamVerifier
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.sim.scenario import paper_scenario

KEY = SecOcKey(bytes.fromhex("00112233445566778899aabbccddeeff"))
PERIOD_S = 0.002
_channels = itertools.count()


class Wall:
    def __init__(self) -> None:
        self.t_s = 1_750_000_000.0

    def __call__(self) -> float:
        return self.t_s


def _command(counter: int, voltage_v: float = 1.0) -> ValveCommandFrame:
    return ValveCommandFrame(voltage_v, ControllerSelection.PROPOSED, DaemonState.ACTIVE,
                             sensor_counter=counter)


def test_only_authenticated_fresh_commands_reach_the_valve(codec: Codec) -> None:
    wall = Wall()
    _, verifier = open_emulator_streams(
        EmulatorFrameSecurity(KEY, authenticate_sensor_frames=False, wall_clock=wall), codec)
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.2,
                        command_verifier=verifier)
    daemon_side = StreamSender.for_frame(codec, ValveCommandFrame, KEY, wall)
    packer, forger = FramePacker(codec), FramePacker(codec)
    rng = random.Random(9)
    log = []
    for k in range(60):
        t_s = k * PERIOD_S
        message = packer.pack(_command(k % 16, 0.05 * k))
        authentication = codec.encode(daemon_side.authenticate(message.data))
        log.append((bytes(message.data), authentication))
        if k >= 30:  # from here on a third node replays and injects before the genuine pair
            old_data, old_authentication = rng.choice(log[:-1])
            core.on_command_data(t_s, 0x110, old_data)
            assert core.on_command_data(t_s, 0x111, old_authentication) is None
            core.on_command_data(t_s, 0x110, bytes(forger.pack(_command(k % 16, 9.9)).data))
            assert core.on_command_data(t_s, 0x111, rng.randbytes(8)) is None
        assert core.on_command_data(t_s, 0x110, message.data) is None  # waits for its MAC
        accepted = core.on_command_data(t_s, 0x111, authentication)
        assert accepted is not None and accepted.valve_voltage_v == pytest.approx(0.05 * k)
        assert core.advance() == pytest.approx(0.05 * k)
        wall.t_s += PERIOD_S
    assert verifier is not None
    assert verifier.counts.accepted == 60 and verifier.counts.stale == 30
    assert verifier.counts.forged == 30 and core.monitor_counts().failures == 0


def test_an_unauthenticated_command_leaves_the_valve_closed(codec: Codec) -> None:
    _, verifier = open_emulator_streams(EmulatorFrameSecurity(KEY, wall_clock=Wall()), codec)
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1,
                        command_verifier=verifier)
    packer = FramePacker(codec)
    for k in range(10):
        assert core.on_command_data(k * PERIOD_S, 0x110, packer.pack(_command(k)).data) is None
        assert core.on_command(k * PERIOD_S, _command(k)) is None
        assert core.advance() == 0.0
    assert core.applied_commands == 0


def test_the_sensor_mac_frames_verify_on_the_daemon_side(codec: Codec) -> None:
    wall = Wall()
    sender, _ = open_emulator_streams(EmulatorFrameSecurity(KEY, wall_clock=wall), codec)
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1, sensor_sender=sender)
    daemon_side = StreamVerifier.for_frame(codec, SensorFrame, KEY, wall_clock=wall)
    packer = FramePacker(codec)
    for _ in range(20):
        message = packer.pack(core.sensor_frame())
        authentication = core.authenticate_sensor(message.data)
        assert isinstance(authentication, SensorAuthenticationFrame)
        daemon_side.on_data(message.data)
        assert daemon_side.verify(authentication.freshness_value,
                                  authentication.authenticator) == bytes(message.data)
        core.advance()
        wall.t_s += PERIOD_S
    plain = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1)
    assert plain.authenticate_sensor(message.data) is None


class DaemonThread(threading.Thread):
    """A daemon core on the bus as the service runs it in lock-step: frame time advances by one
    period per sensor frame; everything it returns is packed and sent."""

    def __init__(self, codec: Codec, channel: str, wall: Wall, secured: bool) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.core = DaemonCore(
            CoreSettings(controller="proposed", rate_hz=1.0 / PERIOD_S), codec,
            sensor_verifier=StreamVerifier.for_frame(codec, SensorFrame, KEY, wall_clock=wall)
            if secured else None,
            command_sender=StreamSender.for_frame(codec, ValveCommandFrame, KEY, wall)
            if secured else None,
        )
        self.packer = FramePacker(codec)
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        frame_time_s = 0.0
        try:
            while not self.stop.is_set():
                message = self.bus.recv(timeout=0.01)
                if message is None:
                    continue
                if message.arbitration_id == 0x100:
                    frame_time_s += PERIOD_S
                for frame in self.core.iterate(frame_time_s, message):
                    self.bus.send(self.packer.pack(frame))
        except BaseException as error:  # reported by the test
            self.error = error
        finally:
            self.bus.shutdown()


def _lockstep(codec: Codec, secured: bool, duration_s: float = 0.5) -> tuple[EmulatorCore, object]:
    channel = f"secured-lockstep-{next(_channels)}"
    wall = Wall()
    sender = verifier = None
    if secured:
        sender, verifier = open_emulator_streams(EmulatorFrameSecurity(KEY, wall_clock=wall),
                                                 codec)
    daemon = DaemonThread(codec, channel, wall, secured)
    daemon.start()
    bus = can.Bus(interface="virtual", channel=channel)
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=duration_s,
                        sensor_sender=sender, command_verifier=verifier)
    try:
        report = run_emulator(core, bus, ServiceSettings(command_timeout_s=2.0))
    finally:
        daemon.stop.set()
        daemon.join(timeout=5.0)
        bus.shutdown()
    assert daemon.error is None
    return core, report


def test_a_secured_lockstep_run_over_the_bus_equals_the_plain_one(codec: Codec) -> None:
    plain, plain_report = _lockstep(codec, secured=False)
    secured, report = _lockstep(codec, secured=True)
    assert plain_report.engaged and report.engaged  # type: ignore[attr-defined]
    assert report.missed_answers == 0 and report.invalid_commands == 0  # type: ignore[attr-defined]
    for name, values in plain.series().items():
        np.testing.assert_array_equal(values, secured.series()[name], err_msg=name)
    assert secured.command_verifier is not None
    counts = secured.command_verifier.counts
    assert counts.accepted >= report.applied_commands  # type: ignore[attr-defined]
    assert counts.forged == counts.stale == counts.unauthenticated_data == 0
