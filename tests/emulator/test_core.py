"""EmulatorCore in simulated time: equality with the offline loop, hold rule, command validity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_emulator.core import HOLD_PERIODS, EmulatorCore, SensorNoise
from plant_emulator.stepper import PLANT_COLUMNS
from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.control.base import Controller, ControlOutput, Measurement
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.measurement import measurement_from_estimate
from pneusus_hil.estimation.velocity import VelocityEstimator
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import plant_kpis
from pneusus_hil.sim.measurement import SensorMeasurement
from pneusus_hil.sim.scenario import paper_scenario
from tests.emulator.conftest import kpis_of

RATE_HZ = 500.0
PERIOD_S = 1.0 / RATE_HZ
DURATION_S = 2.0


class WireQuantizedController:
    """A controller whose command goes through the CAN wire rounding (1 mV), as over the bus."""

    def __init__(self, inner: Controller, codec: Codec) -> None:
        self.inner = inner
        self.codec = codec
        self.name = inner.name
        self.period_s = inner.period_s
        self.signal_names = inner.signal_names

    def reset(self) -> None:
        self.inner.reset()

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        output = self.inner.step(t_s, measurement)
        voltage = self.codec.quantize(ValveCommandFrame, "valve_voltage_v", output.valve_voltage_v)
        return output._replace(valve_voltage_v=voltage)


def command(voltage_v: float, sensor_counter: int = 0,
            state: DaemonState = DaemonState.ACTIVE) -> ValveCommandFrame:
    return ValveCommandFrame(voltage_v, ControllerSelection.PROPOSED, state, sensor_counter)


def run_through_frames(codec: Codec, duration_s: float) -> EmulatorCore:
    """Drive the core with the proposed controller through encoded and decoded frames."""
    scenario = paper_scenario()
    core = EmulatorCore(scenario, PERIOD_S, codec, duration_s=duration_s)
    controller = make_controller("proposed", scenario.controller, RATE_HZ)
    controller.reset()
    estimator = VelocityEstimator()
    sensor_packer, command_packer = FramePacker(codec), FramePacker(codec)
    while not core.finished:
        message = sensor_packer.pack(core.sensor_frame())
        core.expect_answer_to(e2e.counter_of(message.data))
        sensor = codec.decode_message(message)
        assert isinstance(sensor, SensorFrame)
        estimate = estimator.update(sensor.body_height_m, sensor.wheel_height_m, PERIOD_S)
        output = controller.step(
            core.t_s, measurement_from_estimate(estimate, sensor.bellow_pressure_pa)
        )
        reply = command_packer.pack(command(output.valve_voltage_v, sensor.counter))
        assert core.on_command_data(core.t_s, reply.arbitration_id, reply.data) is not None
        core.advance()
    return core


def test_core_through_frames_reproduces_the_offline_run(codec: Codec) -> None:
    scenario = paper_scenario()
    core = run_through_frames(codec, DURATION_S)

    def quantize_height(value: float) -> float:
        return codec.quantize(SensorFrame, "body_height_m", value)

    def quantize_pressure(value: float) -> float:  # the sensor saturates as the emulator's
        low, high = codec.limits(SensorFrame, "bellow_pressure_pa")
        return codec.quantize(SensorFrame, "bellow_pressure_pa", min(max(value, low), high))

    controller = WireQuantizedController(
        make_controller("proposed", scenario.controller, RATE_HZ), codec
    )
    offline = run_closed_loop(
        scenario, controller, RATE_HZ,
        SensorMeasurement(PERIOD_S, quantize_height, quantize_pressure), DURATION_S,
    )
    assert offline.divergence_time_s is None and core.divergence_time_s is None
    series = core.series()
    assert tuple(series) == PLANT_COLUMNS
    for name in PLANT_COLUMNS:
        np.testing.assert_allclose(series[name], offline.series[name], rtol=1e-12, atol=0.0)
    ours, theirs = kpis_of(core), plant_kpis(offline.series, scenario)
    assert ours.keys() == theirs.keys()
    for key, value in theirs.items():
        if math.isnan(value):
            assert math.isnan(ours[key]), key
        else:
            assert ours[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
    assert core.applied_commands == core.step_count and core.missed_periods == 0


def test_hold_rule_closes_the_valve_from_the_fourth_missing_period(codec: Codec) -> None:
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1)
    packer = FramePacker(codec)
    assert core.advance() == 0.0  # no command yet: valve closed
    for voltage in (1.0, 2.0):
        reply = packer.pack(command(voltage))
        core.on_command_data(core.t_s, reply.arbitration_id, reply.data)
        assert core.advance() == voltage
    applied = [core.advance() for _ in range(HOLD_PERIODS + 3)]
    assert applied == [2.0] * HOLD_PERIODS + [0.0] * 3
    assert core.series()["valve_voltage_v"].tolist() == [0.0, 1.0, 2.0, *applied]
    assert core.missed_periods == 1 + HOLD_PERIODS + 3
    reply = packer.pack(command(-1.5))
    core.on_command_data(core.t_s, reply.arbitration_id, reply.data)
    assert core.advance() == -1.5  # a valid command reopens at once


def test_corrupted_or_replayed_commands_are_never_applied(codec: Codec) -> None:
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1)
    packer = FramePacker(codec)
    good = packer.pack(command(1.0))
    assert core.on_command_data(0.0, good.arbitration_id, good.data) is not None
    assert core.advance() == 1.0
    t_s = core.t_s
    replayed = core.on_command_data(t_s, good.arbitration_id, good.data)
    corrupted = bytearray(packer.pack(command(5.0)).data)
    corrupted[3] ^= 0x01
    short = packer.pack(command(6.0)).data[:7]
    assert replayed is None
    assert core.on_command_data(t_s, good.arbitration_id, bytes(corrupted)) is None
    assert core.on_command_data(t_s, good.arbitration_id, short) is None
    assert core.advance() == 1.0  # held, not the replay/corrupted/short ones
    jump = packer.pack(command(4.0))  # counter 4 after 1: a jump of 3, rejected, resyncs
    assert core.on_command_data(core.t_s, jump.arbitration_id, jump.data) is None
    fresh = packer.pack(command(3.0))
    assert core.on_command_data(core.t_s, fresh.arbitration_id, fresh.data) is not None
    assert core.on_command_data(core.t_s, good.arbitration_id, good.data) is None  # older
    assert core.advance() == 3.0
    counts = core.monitor_counts()
    assert (counts.repeated, counts.sequence, counts.crc, counts.length) == (1, 2, 1, 1)
    assert core.invalid_commands == 5
    assert not {4.0, 5.0, 6.0} & set(core.series()["valve_voltage_v"].tolist())


def test_decoded_frames_go_through_the_same_checks(codec: Codec) -> None:
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1)
    first = dataclasses.replace(command(1.0), counter=1)
    assert core.on_command(0.0, first) == first
    assert core.on_command(0.0, first) is None  # repeated counter
    assert core.on_command(0.0, dataclasses.replace(first, valve_voltage_v=math.nan)) is None
    assert core.on_command(0.0, dataclasses.replace(first, valve_voltage_v=2.0, counter=2))
    assert core.advance() == 2.0


def test_lockstep_expectation_ignores_answers_to_other_frames(codec: Codec) -> None:
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=0.1)
    packer = FramePacker(codec)
    core.expect_answer_to(5)
    stale = packer.pack(command(4.0, sensor_counter=4))
    assert core.on_command_data(0.0, stale.arbitration_id, stale.data) is None
    answer = packer.pack(command(2.0, sensor_counter=5))
    assert core.on_command_data(0.0, answer.arbitration_id, answer.data) is not None
    core.expect_answer_to(6)  # a new frame: the unapplied answer to 5 is dropped
    assert core.advance() == 0.0
    assert core.unanswered_commands == 1


def test_sensor_noise_is_seeded_and_clipped_to_the_dbc_range(codec: Codec) -> None:
    scenario = dataclasses.replace(paper_scenario(), initial_state=(0.5, 0.0, 0.0, 0.0, 0.5e5))
    noise = SensorNoise(height_std_m=1e-3, pressure_std_pa=10.0, height_step_m=1e-4, seed=7)
    frames = [EmulatorCore(scenario, PERIOD_S, codec, noise).sensor_frame() for _ in range(2)]
    assert frames[0] == frames[1]
    assert frames[0].body_height_m == codec.limits(SensorFrame, "body_height_m")[1]
    assert frames[0].wheel_height_m == pytest.approx(round(frames[0].wheel_height_m / 1e-4) * 1e-4)
    exact = EmulatorCore(paper_scenario(), PERIOD_S, codec).sensor_frame()
    assert exact == SensorFrame(0.05, 0.0, 0.5e5)
    codec.encode(frames[0])  # always encodable


def test_divergence_ends_the_run(codec: Codec) -> None:
    scenario = dataclasses.replace(paper_scenario(), initial_state=(2.0, 0.0, 0.0, 0.0, 0.5e5))
    core = EmulatorCore(scenario, PERIOD_S, codec, duration_s=0.1)
    core.advance()
    assert core.finished and core.divergence_time_s == 0.0
    assert math.isnan(kpis_of(core)["duration_s"]) and kpis_of(core)["divergence_time_s"] == 0.0
    with pytest.raises(RuntimeError):
        core.advance()
