"""The emulator service over python-can's virtual bus, with a fake daemon thread in-process.

Every wait is bounded (the fake daemon stops on an event and on a deadline; the emulator's
command timeouts are short), so a broken handshake fails fast instead of hanging.
"""

from __future__ import annotations

import itertools
import json
import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from plant_emulator.core import HOLD_PERIODS, EmulatorCore
from plant_emulator.service import (
    KPI_FILE,
    REPORT_FILE,
    SERIES_FILE,
    ServiceSettings,
    run_emulator,
    write_results,
)
from plant_emulator.stepper import PLANT_COLUMNS
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import ControllerSelection, DaemonState, SensorFrame, ValveCommandFrame
from pneusus_hil.cli import emulator as cli
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.measurement import measurement_from_estimate
from pneusus_hil.estimation.velocity import VelocityEstimator
from pneusus_hil.sim.scenario import paper_scenario
from tests.emulator.conftest import kpis_of
from tests.emulator.test_core import PERIOD_S, RATE_HZ, run_through_frames

_channels = itertools.count()
TEST_DEADLINE_S = 30.0


def virtual_bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


class FakeDaemon(threading.Thread):
    """Answers every sensor frame with one command carrying its E2E counter.

    STANDBY (0 V) for the first ``standby_frames`` frames, then ACTIVE with the proposed
    controller, whose time and estimator start at engagement; ``answer`` may drop frames.
    """

    def __init__(self, codec: Codec, channel: str, standby_frames: int = 5,
                 answer: Callable[[int], bool] = lambda index: True) -> None:
        super().__init__(daemon=True)
        self.codec = codec
        self.bus = virtual_bus(channel)
        self.standby_frames = standby_frames
        self.answer = answer
        self.stop = threading.Event()
        self.frames = 0
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._serve()
        except BaseException as error:  # reported by the test
            self.error = error
        finally:
            self.bus.shutdown()

    def _serve(self) -> None:
        scenario = paper_scenario()
        controller = make_controller("proposed", scenario.controller, RATE_HZ)
        estimator = VelocityEstimator()
        packer = FramePacker(self.codec)
        active_steps = 0
        deadline = time.monotonic() + TEST_DEADLINE_S
        while not self.stop.is_set() and time.monotonic() < deadline:
            message = self.bus.recv(timeout=0.01)
            if message is None:
                continue
            frame = self.codec.decode_message(message)
            if not isinstance(frame, SensorFrame):
                continue
            index = self.frames
            self.frames += 1
            if not self.answer(index):
                continue
            if index < self.standby_frames:
                voltage, state = 0.0, DaemonState.STANDBY
            else:
                if active_steps == 0:
                    controller.reset()
                    estimator.reset()
                estimate = estimator.update(frame.body_height_m, frame.wheel_height_m, PERIOD_S)
                output = controller.step(
                    active_steps * PERIOD_S,
                    measurement_from_estimate(estimate, frame.bellow_pressure_pa),
                )
                voltage, state = output.valve_voltage_v, DaemonState.ACTIVE
                active_steps += 1
            command = ValveCommandFrame(voltage, ControllerSelection.PROPOSED, state,
                                        sensor_counter=frame.counter)
            self.bus.send(packer.pack(command))


def run_with_daemon(codec: Codec, settings: ServiceSettings, duration_s: float,
                    **daemon_options) -> tuple[EmulatorCore, object, FakeDaemon]:
    channel = f"emulator-test-{next(_channels)}"
    bus = virtual_bus(channel)
    daemon = FakeDaemon(codec, channel, **daemon_options)
    daemon.start()
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=duration_s)
    try:
        report = run_emulator(core, bus, settings)
    finally:
        daemon.stop.set()
        daemon.join(timeout=5.0)
        bus.shutdown()
    assert daemon.error is None
    return core, report, daemon


def test_lockstep_over_the_bus_equals_the_in_process_frame_run(codec: Codec,
                                                                tmp_path: Path) -> None:
    duration_s = 1.0
    core, report, _ = run_with_daemon(codec, ServiceSettings(), duration_s, standby_frames=7)
    reference = run_through_frames(codec, duration_s)
    assert report.engaged and report.preroll_frames == 8
    assert report.missed_answers == 0 and report.missed_periods == 0
    assert report.periods == core.step_count == reference.step_count
    for name in PLANT_COLUMNS:
        np.testing.assert_array_equal(core.series()[name], reference.series()[name])
    ours, theirs = kpis_of(core), kpis_of(reference)
    assert all(ours[k] == theirs[k] or (math.isnan(ours[k]) and math.isnan(theirs[k]))
               for k in theirs)

    paths = write_results(core, report, tmp_path, kpis_of(core))
    assert [p.name for p in paths] == [KPI_FILE, SERIES_FILE, REPORT_FILE]
    kpis = json.loads((tmp_path / KPI_FILE).read_text())
    assert kpis["divergence_time_s"] is None
    assert kpis["rms_body_displacement_m"] == pytest.approx(ours["rms_body_displacement_m"])
    table = np.genfromtxt(tmp_path / SERIES_FILE, delimiter=",", names=True)
    assert table.dtype.names == PLANT_COLUMNS
    np.testing.assert_array_equal(table["body_height_m"], core.series()["body_height_m"])
    assert json.loads((tmp_path / REPORT_FILE).read_text())["engaged"] is True


def test_lockstep_missing_answers_hold_then_close_the_valve(codec: Codec) -> None:
    silent_from = 14  # frames 0..4 standby, 5..13 active (periods 0..8), then silence
    settings = ServiceSettings(command_timeout_s=0.03)
    core, report, _ = run_with_daemon(codec, settings, 0.05, standby_frames=5,
                                      answer=lambda index: index < silent_from)
    voltage, ages = core.series()["valve_voltage_v"], core.command_ages()
    last = silent_from - report.preroll_frames  # last period the daemon answered
    assert ages[0] == 0 and ages[last + 1 :].tolist() == list(range(1, core.step_count - last))
    for k, age in enumerate(ages):  # under load an answer may miss its timeout: same rule
        expected = voltage[k - age] if 0 < age <= HOLD_PERIODS else voltage[k]
        assert voltage[k] == (0.0 if age > HOLD_PERIODS else expected)
    assert np.all(voltage[last + 1 + HOLD_PERIODS :] == 0.0) and voltage[last - ages[last]] != 0
    assert report.missed_answers == np.count_nonzero(ages) == report.missed_periods
    assert report.closed_periods == np.count_nonzero(ages > HOLD_PERIODS)


def test_lockstep_preroll_gives_up_after_its_timeout(codec: Codec) -> None:
    settings = ServiceSettings(preroll_timeout_s=0.05)
    core, report, _ = run_with_daemon(codec, settings, 0.02, standby_frames=10**9)
    assert not report.engaged and report.preroll_frames >= 1
    assert np.all(core.series()["valve_voltage_v"] == 0.0)  # STANDBY commands are 0 V
    assert report.missed_answers == 0 and report.periods == core.step_count


def test_realtime_is_paced_by_the_wall_clock(codec: Codec) -> None:
    settings = ServiceSettings(mode="realtime", preroll_timeout_s=1.0)
    started = time.monotonic()
    core, report, _ = run_with_daemon(codec, settings, 0.1, standby_frames=3)
    elapsed = time.monotonic() - started
    assert report.engaged and report.preroll_frames >= 4
    assert report.periods == core.step_count == 51
    assert elapsed >= (core.step_count + report.preroll_frames - 1) * PERIOD_S
    assert math.isfinite(report.lateness_max_s) and report.lateness_p50_s >= 0.0
    assert report.applied_commands > 0  # most answers arrive within their period
    assert np.all(np.diff(core.series()["time_s"]) == pytest.approx(PERIOD_S))


def test_cli_runs_a_short_lockstep_run_and_prints_where(codec: Codec, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    channel = "pneusus"
    daemon = FakeDaemon(codec, channel, standby_frames=2)
    daemon.start()
    try:
        code = cli.main(["--interface", "virtual", "--channel", channel, "--duration-s", "0.05",
                         "--out", str(tmp_path), "--command-timeout-s", "0.5"])
    finally:
        daemon.stop.set()
        daemon.join(timeout=5.0)
    assert code == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / KPI_FILE), str(tmp_path / SERIES_FILE),
                       str(tmp_path / REPORT_FILE)]
    assert json.loads((tmp_path / REPORT_FILE).read_text())["periods"] == 26


@pytest.mark.parametrize(("argv", "expected"), [
    (["--timing", "fast"], "--timing = 'fast': allowed: lockstep, realtime"),
    (["--interface", "can9"], "--interface = 'can9': allowed:"),
    (["--rate-hz", "1e9"], "--rate-hz = '1e9': allowed:"),
    (["--noise-m", "nan"], "--noise-m = 'nan': allowed:"),
    (["--scenario", "nope"], "--scenario = 'nope': allowed: paper"),
    (["--seed", "1.5"], "--seed = '1.5': must be an integer"),
])
def test_cli_bad_input_is_one_line_and_exit_2(argv: list[str], expected: str,
                                              capsys: pytest.CaptureFixture) -> None:
    assert cli.main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and expected in error and "Traceback" not in error


def test_a_stop_request_ends_the_run_with_partial_results(codec: Codec) -> None:
    stop = threading.Event()

    def answer(index: int) -> bool:
        if index == 30:
            stop.set()
        return True

    channel = f"emulator-test-{next(_channels)}"
    bus = virtual_bus(channel)
    daemon = FakeDaemon(codec, channel, standby_frames=5, answer=answer)
    daemon.start()
    core = EmulatorCore(paper_scenario(), PERIOD_S, codec, duration_s=1.0)
    try:
        report = run_emulator(core, bus, ServiceSettings(), stop=stop)
    finally:
        daemon.stop.set()
        daemon.join(timeout=5.0)
        bus.shutdown()
    assert report.stopped_early and 20 <= report.periods < core.step_count
    assert kpis_of(core)["duration_s"] == pytest.approx((report.periods - 1) * PERIOD_S)


@pytest.mark.slow
def test_sigint_stops_the_emulator_process_which_still_writes_its_results(tmp_path: Path) -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.cli.emulator", "--interface", "virtual",
         "--out", str(tmp_path), "--preroll-timeout-s", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        assert process.stderr is not None
        first_line = process.stderr.readline()  # printed once the bus is open
        assert "lockstep on virtual" in first_line and time.monotonic() < deadline
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130, err
    assert "interrupted after 0 periods" in err and "Traceback" not in err
    assert out.split()[0] == str(tmp_path / KPI_FILE)
    assert json.loads((tmp_path / REPORT_FILE).read_text())["stopped_early"] is True
