"""Fault reactions of the daemon's control core, in simulated time (no bus, no clock)."""

from __future__ import annotations

import math
import random

import pytest

from plant_emulator.faults import Delivery
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import DaemonState, SensorFrame, ValveCommandFrame
from pneusus_hil.daemon.core import CoreSettings, DaemonCore

PERIOD_S = 0.002
CODEC = Codec.from_dbc()


class Bench:
    """Feeds sensor frames into a core at the control period and collects its commands."""

    def __init__(self) -> None:
        self.core = DaemonCore(CoreSettings(controller="proposed", rate_hz=1.0 / PERIOD_S), CODEC)
        self.packer = FramePacker(CODEC)
        self.k = 0
        self.commands: list[tuple[int, ValveCommandFrame]] = []

    @property
    def t_s(self) -> float:
        return self.k * PERIOD_S

    def period(
        self, send: bool = True, data: bytes | None = None, body_height_m: float = 0.01
    ) -> list:
        received = None
        if send:
            if data is None:
                message = self.packer.pack(SensorFrame(body_height_m, 0.0, 2000.0))
                data = bytes(message.data)
            received = Delivery(0.0, 0x100, data)
        out = self.core.iterate(self.t_s, received)
        for frame in out:
            if isinstance(frame, ValveCommandFrame):
                self.commands.append((self.k, frame))
        self.k += 1
        return out

    def run_until_active(self, limit: int = 500) -> None:
        for _ in range(limit):
            self.period()
            if self.core.state is DaemonState.ACTIVE:
                return
        raise AssertionError("the core never became ACTIVE")


def test_sensor_frames_stopping_goes_safe_within_three_periods_with_zero_volts() -> None:
    bench = Bench()
    bench.run_until_active()
    for _ in range(20):
        bench.period()
    assert bench.core.state is DaemonState.ACTIVE
    assert bench.commands[-1][1].valve_voltage_v != 0.0
    last_frame_k = bench.k - 1
    for _ in range(3):
        bench.period(send=False)
    assert bench.core.state is DaemonState.SAFE
    safe = [(k, c) for k, c in bench.commands if c.daemon_state is DaemonState.SAFE]
    assert safe and safe[0][0] - last_frame_k <= 3
    assert all(c.valve_voltage_v == 0.0 for _, c in safe)


def test_valid_frames_returning_go_standby_then_active_and_restart_controller_time() -> None:
    bench = Bench()
    bench.run_until_active()
    for _ in range(10):
        bench.period(send=False)
    assert bench.core.state is DaemonState.SAFE
    engagements = bench.core.counters.engagements
    seen = []
    for _ in range(300):
        bench.period()
        seen.append(bench.core.state)
        if bench.core.state is DaemonState.ACTIVE:
            break
    assert DaemonState.STANDBY in seen
    assert seen[-1] is DaemonState.ACTIVE
    assert bench.core.counters.engagements == engagements + 1


def test_corrupted_and_replayed_frames_never_reach_the_controller() -> None:
    bench = Bench()
    bench.run_until_active()
    steps = bench.core.counters.control_steps
    good = bytes(bench.packer.pack(SensorFrame(0.01, 0.0, 2000.0)).data)
    bench.period(data=good)
    assert bench.core.counters.control_steps == steps + 1
    corrupted = bytearray(bytes(bench.packer.pack(SensorFrame(0.05, 0.0, 2000.0)).data))
    corrupted[3] ^= 0x10
    assert bench.core.on_frame(bench.t_s, 0x100, bytes(corrupted)) == []
    assert bench.core.on_frame(bench.t_s, 0x100, good) == []  # replay of an accepted frame
    assert bench.core.counters.control_steps == steps + 1
    counts = bench.core.monitor.counts(SensorFrame)
    assert counts.crc >= 1 and counts.repeated >= 1


def test_emulator_restart_is_recovered_without_restarting_the_daemon() -> None:
    bench = Bench()
    bench.run_until_active()
    for _ in range(50):
        bench.period(send=False)  # the emulator is down
    assert bench.core.state is DaemonState.SAFE
    bench.packer = FramePacker(CODEC)  # a restarted emulator counts from 1 again
    for _ in range(300):
        bench.period()
        if bench.core.state is DaemonState.ACTIVE:
            break
    assert bench.core.state is DaemonState.ACTIVE


@pytest.mark.parametrize("seed", range(3))
def test_garbage_on_the_bus_never_produces_an_out_of_range_or_non_finite_command(seed: int) -> None:
    rng = random.Random(seed)
    bench = Bench()
    bench.run_until_active()
    for _ in range(2000):
        if rng.random() < 0.5:
            data = bytes(rng.getrandbits(8) for _ in range(rng.choice((0, 3, 8, 8, 8))))
            out = bench.core.on_frame(bench.t_s, rng.choice((0x100, 0x110, 0x180, 0x7FF)), data)
        else:
            height = rng.choice((0.0, 0.19, -0.19, 0.01, 0.2))
            out = bench.period(body_height_m=height)
        for frame in out:
            if isinstance(frame, ValveCommandFrame):
                assert math.isfinite(frame.valve_voltage_v)
                assert abs(frame.valve_voltage_v) <= 10.0


class _RecordingController:
    """Passes every step to ``inner`` and keeps the measurements it was given."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.measurements: list = []

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def step(self, t_s: float, measurement):
        self.measurements.append(measurement)
        return self.inner.step(t_s, measurement)


@pytest.mark.parametrize("mode", ["zero", "estimated"])
def test_the_controller_gets_the_gauge_pressure_minus_the_static_reference(mode: str) -> None:
    """A physical corner at rest under 700 kg: heights 10 mm down (tire), 6.1 bar gauge on the
    wire. ``estimated`` gives the controller the deviation from its estimate of the static
    pressure (0 at rest, also in a bridged period); ``zero`` the reading itself (the paper)."""
    from pneusus_hil.estimation.static_pressure import StaticPressureSettings

    settings = StaticPressureSettings(mode=mode)
    gauge_pa = (700.0 * settings.gravity_m_s2 - settings.spring_force_at_ride_height_n) / (
        settings.bellow_area_m2)
    frame = SensorFrame(-0.01, -0.01, CODEC.quantize(SensorFrame, "bellow_pressure_pa", gauge_pa))
    core = DaemonCore(CoreSettings(controller="passive", rate_hz=1.0 / PERIOD_S,
                                   static_pressure=settings), CODEC)
    recorder = _RecordingController(core.controller)
    core.controller = recorder
    packer = FramePacker(CODEC)
    k = 0
    while len(recorder.measurements) < 30 and k < 1000:
        core.iterate(k * PERIOD_S, Delivery(0.0, 0x100, bytes(packer.pack(frame).data)))
        k += 1
    core.iterate((k + 0.6) * PERIOD_S)  # a missing frame: bridged on the held estimate
    assert core.state is DaemonState.ACTIVE and core.counters.held_periods == 1
    pressures = [m.bellow_pressure_pa for m in recorder.measurements]
    assert len(pressures) == 31
    expected = frame.bellow_pressure_pa if mode == "zero" else 0.0
    assert pressures == pytest.approx([expected] * len(pressures), abs=1.0)


def test_the_core_keeps_the_estimate_its_controller_was_given() -> None:
    """``last_estimate`` (what telemetry plots; the estimator is a compiled class that nothing
    can wrap) is the estimate of the latest frame: the controller's measurement came from it."""
    core = DaemonCore(CoreSettings(controller="passive", rate_hz=1.0 / PERIOD_S), CODEC)
    assert core.last_estimate is None
    recorder = _RecordingController(core.controller)
    core.controller = recorder
    packer = FramePacker(CODEC)
    k = 0
    while len(recorder.measurements) < 20 and k < 1000:
        height_m = 0.002 * math.sin(6.0 * k * PERIOD_S)
        core.iterate(k * PERIOD_S, packer.pack(SensorFrame(height_m, 0.0, 0.0)))
        k += 1
        estimate = core.last_estimate
        assert estimate is not None and math.isfinite(estimate.body_velocity_m_s)
    assert len(recorder.measurements) == 20
    latest = recorder.measurements[-1]
    assert latest.body_velocity_m_s == estimate.body_velocity_m_s
    assert latest.wheel_velocity_m_s == estimate.wheel_velocity_m_s
