"""Emulator core and daemon core back to back, lock-step in simulated time, streams authenticated.

A genuine run with both streams authenticated gives exactly the plant series of the run
without authentication, also while a third node replays recorded frames and injects forged
ones in both directions.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import numpy as np
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.frame_security import EmulatorFrameSecurity, open_emulator_streams
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.can.secoc import SecOcKey, StreamSender, StreamVerifier
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.sim.scenario import paper_scenario

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes.fromhex("f0e1d2c3b4a5968778695a4b3c2d1e0f"))
PERIOD_S = 0.002
DURATION_S = 1.0


class Wall:
    def __init__(self) -> None:
        self.t_s = 1_750_000_000.0

    def __call__(self) -> float:
        return self.t_s


@dataclass
class Frame:
    arbitration_id: int
    data: bytes


@dataclass
class Run:
    series: dict[str, np.ndarray]
    emulator: EmulatorCore
    daemon: DaemonCore
    replayed: int = 0
    injected: int = 0
    engaged: bool = True
    states: list = field(default_factory=list)


def run(secured: bool, attack: bool) -> Run:
    """Pre-roll (plant frozen at t = 0 until the daemon answers ACTIVE), then 1 s lock-step."""
    wall = Wall()
    sender = verifier = None
    if secured:
        sender, verifier = open_emulator_streams(EmulatorFrameSecurity(KEY, wall_clock=wall), CODEC)
    emulator = EmulatorCore(paper_scenario(), PERIOD_S, CODEC, duration_s=DURATION_S,
                            sensor_sender=sender, command_verifier=verifier)
    daemon = DaemonCore(
        CoreSettings(controller="proposed", rate_hz=1.0 / PERIOD_S), CODEC,
        sensor_verifier=StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=wall)
        if secured else None,
        command_sender=StreamSender.for_frame(CODEC, ValveCommandFrame, KEY, wall)
        if secured else None,
    )
    result = Run({}, emulator, daemon)
    sensor_packer, command_packer, forger = FramePacker(CODEC), FramePacker(CODEC), \
        FramePacker(CODEC)
    rng = random.Random(8)
    sensor_log: list[list[Frame]] = []
    command_log: list[list[Frame]] = []
    frame_index = 0
    preroll = True
    while not emulator.finished:
        t_s = frame_index * PERIOD_S  # the daemon's frame time
        message = sensor_packer.pack(emulator.sensor_frame())
        emulator.expect_answer_to(message.data[1] & 0x0F)
        genuine = [Frame(message.arbitration_id, bytes(message.data))]
        authentication = emulator.authenticate_sensor(message.data)
        if authentication is not None:
            genuine.append(Frame(0x101, CODEC.encode(authentication)))
        to_daemon = list(genuine)
        if attack and len(sensor_log) > 20:
            fake = forger.pack(SensorFrame(rng.uniform(-0.05, 0.05), 0.0, 0.0))
            to_daemon = [*rng.choice(sensor_log), genuine[0],
                         Frame(0x100, bytes(fake.data)), Frame(0x100, rng.randbytes(8)),
                         *genuine[1:], Frame(0x101, rng.randbytes(8)), *rng.choice(sensor_log)]
            result.replayed += 2
            result.injected += 3
        sensor_log.append(genuine)
        answers: list[Frame] = []
        for frame in to_daemon:
            for out in daemon.iterate(t_s, frame):
                packed = command_packer.pack(out)
                answers.append(Frame(packed.arbitration_id, bytes(packed.data)))
        answers += [Frame(m.arbitration_id, bytes(m.data))
                    for m in map(command_packer.pack, daemon.iterate(t_s))]
        commands = [a for a in answers if a.arbitration_id in (0x110, 0x111)]
        to_emulator = list(answers)
        if attack and len(command_log) > 20:
            forged = forger.pack(ValveCommandFrame(
                9.9, daemon.selection, daemon.state, message.data[1] & 0x0F))
            to_emulator = [*rng.choice(command_log), Frame(0x110, bytes(forged.data)),
                           *answers, Frame(0x111, rng.randbytes(8)), *rng.choice(command_log)]
        command_log.append(commands)
        for frame in to_emulator:
            emulator.on_command_data(t_s, frame.arbitration_id, frame.data)
        result.states.append(daemon.state)
        frame_index += 1
        wall.t_s += PERIOD_S
        if preroll:
            if not emulator.engaged_answer_pending:
                emulator.discard_pending()
                if frame_index >= 2000:  # 4 s of pre-roll: it never engaged
                    result.engaged = False
                    break
                continue
            preroll = False
        emulator.advance()
    result.series = emulator.series()
    return result


@pytest.mark.slow  # 1 s of plant time plus the pre-roll, three runs
def test_an_authenticated_run_equals_the_plain_one_even_under_replay_and_injection() -> None:
    plain = run(secured=False, attack=False)
    secured = run(secured=True, attack=False)
    attacked = run(secured=True, attack=True)
    assert plain.engaged and secured.engaged and attacked.engaged
    assert plain.series.keys() == secured.series.keys() == attacked.series.keys()
    for name, values in plain.series.items():
        assert np.array_equal(values, secured.series[name]), name
        assert np.array_equal(values, attacked.series[name]), name
    steps = len(plain.series["valve_voltage_v"])
    assert steps == round(DURATION_S / PERIOD_S) + 1
    assert np.count_nonzero(plain.series["valve_voltage_v"]) > 0.9 * steps  # it did control
    sensor = attacked.daemon.sensor_verifier
    commands = attacked.emulator.command_verifier
    assert sensor is not None and commands is not None
    assert attacked.replayed > 900 and attacked.injected > 1400
    # Every replayed frame was recognised as stale (recent replays), none got through.
    assert sensor.counts.accepted == secured.daemon.sensor_verifier.counts.accepted
    assert sensor.counts.stale == attacked.replayed
    assert commands.counts.accepted == secured.emulator.command_verifier.counts.accepted
    assert commands.counts.stale >= attacked.replayed
    assert attacked.daemon.monitor.counts(SensorFrame).failures == 0


@pytest.mark.slow
def test_without_authentication_the_same_attack_changes_the_run() -> None:
    """For contrast: the attack is not harmless by construction."""
    plain = run(secured=False, attack=False)
    attacked = run(secured=False, attack=True)
    assert plain.engaged
    assert not attacked.engaged or not np.array_equal(plain.series["valve_voltage_v"],
                                                      attacked.series["valve_voltage_v"])
