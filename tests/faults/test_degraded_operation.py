"""Daemon core under missing, late and implausible sensor frames (simulated time, no plant)."""

from __future__ import annotations

import math

import pytest

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import DaemonState, FaultFlag, SensorFrame, ValveCommandFrame
from pneusus_hil.control.funnel import FunnelSettings
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from tests.estimation.replaced_update import ReplacedUpdate

PERIOD_S = 0.002
CODEC = Codec.from_dbc()

NO_STUCK_CHECK = StuckReadingSettings(body_height_time_s=0.0, bellow_pressure_time_s=0.0)


class Bench:
    """Sensor frames at the control period into a core, watchdog ticks at quarter periods."""

    def __init__(self, **settings: object) -> None:
        # its sensor frames repeat one pressure beside an open valve: what the stuck-pressure
        # check is for (tests/daemon/test_stuck_readings.py), not what this bench tests
        settings.setdefault("stuck_readings", NO_STUCK_CHECK)
        self.core = DaemonCore(CoreSettings(rate_hz=1.0 / PERIOD_S, **settings), CODEC)
        self.packer = FramePacker(CODEC)
        self.k = 0
        self.commands: list[tuple[int, ValveCommandFrame]] = []
        self.states: list[DaemonState] = []

    def period(self, send: bool = True, body_height_m: float = 0.01,
               pressure_pa: float = 2000.0) -> None:
        t_s = self.k * PERIOD_S
        frame = self.packer.pack(SensorFrame(body_height_m, 0.0, pressure_pa))  # counter runs on
        out = self.core.iterate(t_s, frame if send else None)
        for quarter in range(1, 4):
            out += self.core.iterate(t_s + quarter * PERIOD_S / 4)
        for item in out:
            if isinstance(item, ValveCommandFrame):
                self.commands.append((self.k, item))
                assert math.isfinite(item.valve_voltage_v) and abs(item.valve_voltage_v) <= 10
        self.states.append(self.core.state)
        self.k += 1

    def run_until_active(self) -> None:
        for _ in range(500):
            self.period()
            if self.core.state is DaemonState.ACTIVE:
                for _ in range(20):
                    self.period()
                return
        raise AssertionError("never ACTIVE")

    def commands_in(self, k: int) -> list[ValveCommandFrame]:
        return [command for index, command in self.commands if index == k]


@pytest.mark.parametrize("missing", [1, 2])
def test_one_or_two_missing_frames_are_bridged_on_the_held_estimate(missing: int) -> None:
    bench = Bench()
    bench.run_until_active()
    steps = bench.core.counters.control_steps
    first_missing = bench.k
    for _ in range(missing):
        bench.period(send=False)
    bench.period()
    assert set(bench.states[-missing - 1:]) == {DaemonState.ACTIVE}
    for k in range(first_missing, first_missing + missing):
        (held,) = bench.commands_in(k)  # 1.5 periods after the frame before it
        assert held.daemon_state is DaemonState.ACTIVE and held.sensor_counter == 0
    assert bench.core.counters.held_periods == missing
    assert bench.core.counters.control_steps == steps + missing + 1  # one step per period
    counts = bench.core.monitor.counts(SensorFrame)
    assert counts.sequence == 0  # the frame after the gap is accepted:
    if missing == 1:
        assert counts.lost_frames == 1
    else:  # 3 periods after the last one is also the timeout; which one counts is rounding
        assert (counts.lost_frames, counts.timeout) in ((2, 0), (0, 1))


def test_a_third_missing_frame_is_the_timeout_and_safe_with_zero_volts() -> None:
    bench = Bench()
    bench.run_until_active()
    for _ in range(4):
        bench.period(send=False)
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.counters.held_periods == 2
    safe = [command for _, command in bench.commands if command.daemon_state is DaemonState.SAFE]
    assert safe and all(command.valve_voltage_v == 0.0 for command in safe)


def test_without_the_hold_a_missing_frame_sends_nothing_and_a_gap_of_two_is_rejected() -> None:
    bench = Bench(hold_missing_periods=0)
    bench.run_until_active()
    k = bench.k
    bench.period(send=False)
    bench.period(send=False)
    assert bench.commands_in(k) == [] and bench.commands_in(k + 1) == []
    bench.period()  # 3 periods after the last frame: rejected as a jump, or the timeout
    counts = bench.core.monitor.counts(SensorFrame)
    assert (counts.sequence, counts.timeout) in ((1, 0), (0, 1))
    assert counts.lost_frames == 0 and bench.core.counters.held_periods == 0
    with pytest.raises(ValueError):
        Bench(hold_missing_periods=3)


def test_the_hold_is_only_for_an_engaged_daemon() -> None:
    bench = Bench()
    for _ in range(5):
        bench.period()
    assert bench.core.state is DaemonState.INIT
    bench.period(send=False)
    assert bench.core.counters.held_periods == 0


def test_the_held_estimate_follows_the_estimated_velocity() -> None:
    # The estimator converges on this synthetic ramp only after the restart that follows the
    # paper funnel's loss (the re-planning funnel does not break, so the estimate keeps its
    # drift); pinned to the paper funnel to keep the test's premise.
    bench = Bench(controller_parameters=ControllerParameters(funnel=FunnelSettings(mode="paper")))
    bench.run_until_active()
    for _ in range(60):  # the body rises at 0.05 m/s
        bench.period(body_height_m=0.01 + 0.05 * PERIOD_S * (bench.k - 60))
    before = bench.core.last_output.signals["tracking_error_m"]
    bench.period(send=False)  # its held period runs 1.75 periods after the last frame
    first = bench.core.last_output.signals["tracking_error_m"]
    assert first == pytest.approx(before + 0.05 * PERIOD_S, abs=2e-5)
    bench.period(send=False)
    second = bench.core.last_output.signals["tracking_error_m"]
    assert second == pytest.approx(before + 2 * 0.05 * PERIOD_S, abs=2e-5)


def _ramp_out_of_the_funnel(bench: Bench, periods: int = 300) -> None:
    for index in range(periods):  # 0.25 m/s: out of the funnel after about 0.1 s
        bench.period(body_height_m=min(0.01 + 0.25 * PERIOD_S * index, 0.15))


def test_leaving_the_funnel_stops_a_ppf_controller_and_it_re_engages_fresh() -> None:
    bench = Bench()
    bench.run_until_active()
    engagements = bench.core.counters.engagements
    _ramp_out_of_the_funnel(bench)
    assert bench.core.counters.funnel_losses >= 1
    assert DaemonState.SAFE in bench.states
    assert bench.core.counters.engagements > engagements  # it re-engaged with rho_0
    assert bench.core.state_machine.safe_entries >= 1


def test_funnel_supervision_can_be_switched_off_and_ignores_non_ppf_controllers() -> None:
    for settings in ({"funnel_loss_periods": 0}, {"controller": "cfc"}):
        bench = Bench(**settings)
        bench.run_until_active()
        _ramp_out_of_the_funnel(bench)
        assert bench.core.counters.funnel_losses == 0
        assert bench.core.state is DaemonState.ACTIVE


def test_a_reading_at_its_range_limit_is_flagged_not_safe() -> None:
    bench = Bench()
    bench.run_until_active()
    bench.period(pressure_pa=1_368_000.0)
    assert bench.core.fault_flags & FaultFlag.MEASUREMENT_RANGE
    assert bench.core.counters.range_periods == 1
    assert bench.core.state is DaemonState.ACTIVE
    bench.period()
    assert not bench.core.fault_flags & FaultFlag.MEASUREMENT_RANGE


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_height_at_its_range_limit_closes_the_valve_until_it_is_back_in_range(
        sign: float) -> None:
    """Absolute heights beyond the sensor's range (a road whose level leaves it): SAFE, 0 V,
    and after the readings are back in range the ordinary recovery re-engages, with the
    estimator restarted (README, hills)."""
    bench = Bench()
    bench.run_until_active()
    high_m = CODEC.limits(SensorFrame, "body_height_m")[1]
    engagements = bench.core.counters.engagements
    for _ in range(30):
        bench.period(body_height_m=sign * high_m)
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.fault_flags & FaultFlag.MEASUREMENT_RANGE
    assert bench.core.counters.height_range_periods == 30
    assert bench.core.counters.safe_episodes == {"height readings at their range limit": 1}
    assert all(command.valve_voltage_v == 0.0 for _, command in bench.commands[-25:])
    for _ in range(100):
        bench.period()
    assert bench.core.state is DaemonState.ACTIVE
    assert bench.core.counters.engagements == engagements + 1


def test_one_period_just_inside_the_height_range_is_not_saturated() -> None:
    bench = Bench()
    bench.run_until_active()
    inside_m = CODEC.limits(SensorFrame, "body_height_m")[1] - 1e-4
    bench.period(body_height_m=inside_m)
    assert bench.core.counters.height_range_periods == 0
    assert not bench.core.fault_flags & FaultFlag.MEASUREMENT_RANGE


def test_a_command_that_drives_a_saturated_pressure_reading_further_out_becomes_0_v() -> None:
    bench = Bench()
    low_pa, high_pa = CODEC.limits(SensorFrame, "bellow_pressure_pa")
    core = bench.core
    at_bottom = SensorFrame(0.0, 0.0, low_pa)
    at_top = SensorFrame(0.0, 0.0, high_pa)
    inside = SensorFrame(0.0, 0.0, 0.5 * (low_pa + high_pa))
    assert core.guard_pressure_range(at_bottom, -4.0) == 0.0  # venting at the bottom: stopped
    assert core.guard_pressure_range(at_bottom, 4.0) == 4.0  # filling back: allowed
    assert core.guard_pressure_range(at_top, 4.0) == 0.0  # filling at the top: stopped
    assert core.guard_pressure_range(at_top, -4.0) == -4.0
    assert core.guard_pressure_range(inside, -4.0) == -4.0
    assert core.guard_pressure_range(None, -4.0) == -4.0
    assert core.counters.range_guarded_periods == 2


def test_a_period_whose_arithmetic_fails_ends_in_safe_and_the_daemon_recovers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The net under the estimator's and the controllers' own guards: an OverflowError out of
    a period (what the wheel hop once raised, README) is a SAFE episode at 0 V, counted, not
    the end of the process; the ordinary recovery re-engages once the periods compute again."""
    bench = Bench()
    bench.run_until_active()
    engagements = bench.core.counters.engagements
    estimator = bench.core.estimator

    def overflowing(*arguments: object, **keywords: object) -> object:
        raise OverflowError("cannot convert float infinity to integer")

    monkeypatch.setattr(bench.core, "estimator", ReplacedUpdate(estimator, overflowing))
    for _ in range(5):
        bench.period()
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.counters.computation_failures == 5
    assert bench.core.counters.safe_episodes == {"a control period's computation failed": 1}
    assert bench.core.fault_flags & FaultFlag.INTERNAL
    assert all(command.valve_voltage_v == 0.0 for _, command in bench.commands[-5:])
    monkeypatch.setattr(bench.core, "estimator", estimator)
    for _ in range(200):
        bench.period()
    assert bench.core.state is DaemonState.ACTIVE
    assert bench.core.counters.engagements == engagements + 1
    assert bench.core.counters.computation_failures == 5


def test_a_failing_period_sends_one_command_and_no_extra_status_frames(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure that repeats every period must not flood the bus: the failing period sends
    its 0 V command as every period does, and the status frames keep their schedule."""
    healthy, failing = Bench(), Bench()
    for bench in (healthy, failing):
        bench.run_until_active()
    monkeypatch.setattr(failing.core, "estimator", ReplacedUpdate(
        failing.core.estimator, lambda *arguments, **keywords: math.log(-1.0)))  # ValueError
    t_s = failing.k * PERIOD_S
    frame = failing.packer.pack(SensorFrame(0.01, 0.0, 2000.0))
    out = failing.core.iterate(t_s, frame)
    reference = healthy.core.iterate(t_s, healthy.packer.pack(SensorFrame(0.01, 0.0, 2000.0)))
    assert failing.core.counters.computation_failures == 1
    assert [type(item) for item in out] == [type(item) for item in reference]
    commands = [item for item in out if isinstance(item, ValveCommandFrame)]
    assert len(commands) == 1 and commands[0].valve_voltage_v == 0.0
    assert commands[0].daemon_state is DaemonState.SAFE


def test_the_estimation_counts_outlive_the_reset_of_a_failed_period(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A failed period resets the estimator, and with it its counters; the run's totals (the
    daemon's summary) keep what was rejected before."""
    bench = Bench()
    bench.run_until_active()
    bench.period(body_height_m=0.1)  # a 9 cm spike: rejected by the validator
    assert bench.core.estimation_counts().rejected_body_samples == 1
    estimator = bench.core.estimator
    monkeypatch.setattr(bench.core, "estimator", ReplacedUpdate(
        estimator, lambda *arguments, **keywords: math.log(-1.0)))  # ValueError
    bench.period()
    monkeypatch.setattr(bench.core, "estimator", estimator)
    for _ in range(100):
        bench.period()
    assert estimator.rejected_body_samples == 0  # its own count restarted with it
    counts = bench.core.estimation_counts()
    assert counts.rejected_body_samples == 1 and counts.any()
    assert bench.core.counters.computation_failures == 1
