"""The demo's Rerun recording, read back: entities, one row per period, values equal the CSV.

One short lock-step demo (1 s at 500 Hz, simulated time) with the default file telemetry;
both processes write into one recording, merged into ``OUT/telemetry.rrd``.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from pneusus_hil.telemetry.layout import (
    APPLICATION_ID,
    DAEMON_LAYOUT,
    EMULATOR_LAYOUT,
    ESTIMATOR_ERROR_PLOT,
    PLANT_TIMELINE,
)
from pneusus_hil.telemetry.readback import entity_paths, read_scalars, static_entities
from tests.telemetry.demo_run import DURATION_S, RATE_HZ, DemoRun, shared_demo

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

STATE_ACTIVE = 2.0
HALF_VOLTAGE_STEP_V = 0.0005 + 1e-12
HALF_HEIGHT_STEP_M = 5e-6 + 1e-12


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    return shared_demo(tmp_path_factory)


@pytest.fixture(scope="module")
def csv(demo: DemoRun) -> dict[str, np.ndarray]:
    data = np.genfromtxt(demo.series_csv, delimiter=",", names=True)
    return {name: np.asarray(data[name]) for name in data.dtype.names}


@pytest.fixture(scope="module")
def scalars(demo: DemoRun) -> dict:
    return read_scalars(demo.recording)


def _plant_ns(csv: dict[str, np.ndarray]) -> np.ndarray:
    return np.rint(csv["time_s"] * 1e9).astype(np.int64)


def test_the_demo_saves_one_recording_and_says_how_to_open_it(demo: DemoRun) -> None:
    assert demo.recording.is_file()
    assert f"rerun {demo.recording}" in demo.stdout
    assert not (demo.out_dir / "telemetry").exists(), "parts are merged and removed"
    assert f"rows to {demo.recording}, none lost" in demo.stdout  # the daemon's line
    assert f"rows to {demo.recording}, none lost" in demo.stderr  # the emulator's line
    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify",
                             str(demo.recording)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_one_recording_one_application_and_a_blueprint(demo: DemoRun) -> None:
    reader = RrdReader(str(demo.recording))
    recordings = reader.recordings()
    assert len(recordings) == 1, "daemon and emulator share the recording id"
    assert recordings[0].application_id == APPLICATION_ID
    assert len(reader.blueprints()) == 1, "the blueprint is sent once"


def test_entity_paths_of_the_domain_layout(demo: DemoRun) -> None:
    paths = entity_paths(demo.recording)
    expected = {f"/{plot.entity}" for plot in (*DAEMON_LAYOUT.plots, *EMULATOR_LAYOUT.plots)}
    expected |= {f"/{ESTIMATOR_ERROR_PLOT.entity}", "/daemon_state/events"}
    expected |= {f"/quarter_car/{part}" for part in ("road", "wheel", "bellow", "body", "rest")}
    assert expected <= paths, sorted(expected - paths)
    styled = static_entities(demo.recording)
    assert {f"/{plot.entity}" for plot in DAEMON_LAYOUT.plots} <= styled, "names logged static"


def test_emulator_series_equal_the_csv_row_for_row(scalars: dict,
                                                   csv: dict[str, np.ndarray]) -> None:
    assert len(csv["time_s"]) == round(DURATION_S * RATE_HZ) + 1
    pairs = {
        "/body_displacement/emulator": ["body_height_m"],
        "/body_acceleration/emulator": ["body_acceleration_m_s2"],
        "/suspension/emulator": ["relative_suspension_deflection", "relative_tire_force"],
        "/valve_voltage/emulator": ["valve_voltage_v"],
        "/estimator/body_velocity/emulator": ["body_velocity_m_s"],
        "/estimator/wheel_velocity/emulator": ["wheel_velocity_m_s"],
    }
    for entity, columns in pairs.items():
        times, values = scalars[entity].on(PLANT_TIMELINE)
        np.testing.assert_array_equal(times, _plant_ns(csv), err_msg=entity)
        expected = np.column_stack([csv[name] for name in columns])
        np.testing.assert_array_equal(values, expected, err_msg=entity)


def test_daemon_has_one_row_per_control_step_aligned_with_the_plant(
        scalars: dict, csv: dict[str, np.ndarray]) -> None:
    plant_ns = _plant_ns(csv)
    times, commanded = scalars["/valve_voltage/daemon"].on(PLANT_TIMELINE)
    in_run = (times >= 0) & (times <= plant_ns[-1])
    np.testing.assert_array_equal(times[in_run], plant_ns)  # every period once, same instant
    # Commanded (daemon, before the 1 mV wire step) against applied (emulator, from the wire).
    difference = np.abs(commanded[in_run, 1] - csv["valve_voltage_v"])
    assert np.max(difference) <= HALF_VOLTAGE_STEP_V
    _, measured = scalars["/body_displacement/daemon"].on(PLANT_TIMELINE)
    true_height = csv["body_height_m"]
    assert np.max(np.abs(measured[in_run, 0] - true_height)) <= HALF_HEIGHT_STEP_M
    for entity in ("/tracking_error/daemon", "/loop_timing/daemon", "/body_acceleration/daemon",
                   "/estimator/body_velocity/daemon", "/estimator/wheel_velocity/daemon"):
        entity_times, values = scalars[entity].on(PLANT_TIMELINE)
        running = (entity_times >= 0) & (entity_times <= plant_ns[-1])
        np.testing.assert_array_equal(entity_times[running], plant_ns, err_msg=entity)
        finite = values[running][1:]  # the first period has no previous one for the jitter
        assert np.all(np.isfinite(finite)), entity
    # Held values (adaptation at its bound, counters, the state) are recorded as the first and
    # last row of each run of identical rows: a few rows, the run's first and last period.
    for entity in ("/nussbaum/daemon", "/theta/daemon", "/bus_health/daemon",
                   "/daemon_state/daemon", "/loop_overruns/daemon"):
        entity_times, values = scalars[entity].on(PLANT_TIMELINE)
        running = (entity_times >= 0) & (entity_times <= plant_ns[-1])
        assert set(entity_times[running]) <= set(plant_ns), entity
        # The series reaches the end of the run: its last kept row is the run's last period,
        # or later when the daemon ran a period after the emulator stopped (a watchdog period
        # in lock-step after the wall-clock silence: under load a row at 13.0 s of plant time
        # was seen, the demo's shutdown taking that long), which ends the run of
        # identical rows instead; the value at the last period is then the last kept row's at
        # or before it, as for every period.
        assert entity_times[running][-1] == plant_ns[-1] or (
            entity_times.max() > plant_ns[-1]), entity
        assert np.all(np.isfinite(values[running])), entity
        if entity == "/loop_overruns/daemon":
            # In lock-step a period whose handling took longer than a period of wall time still
            # counts (how often depends on the machine's load): each increase is a new run.
            increases = values[running][-1, 0] - values[running][0, 0]
            assert running.sum() <= 2 * (increases + 1), entity
        else:
            assert running.sum() < len(plant_ns) / 10, entity
    state_times, state = scalars["/daemon_state/daemon"].on(PLANT_TIMELINE)
    assert np.all(state[(state_times >= 0) & (state_times <= plant_ns[-1]), 0] == STATE_ACTIVE)


def test_pre_engagement_rows_are_on_the_daemon_time_line_only(scalars: dict) -> None:
    entity = scalars["/daemon_state/daemon"]
    daemon_times, states = entity.on("daemon_time")
    plant_times, _ = entity.on(PLANT_TIMELINE)
    assert len(daemon_times) > len(plant_times), "INIT/STANDBY rows before the engagement"
    assert states[0, 0] == 0.0  # INIT


def test_estimator_error_is_estimate_minus_truth(scalars: dict,
                                                 csv: dict[str, np.ndarray]) -> None:
    times, error = scalars[f"/{ESTIMATOR_ERROR_PLOT.entity}"].on(PLANT_TIMELINE)
    estimate_times, estimate = scalars["/estimator/body_velocity/daemon"].on(PLANT_TIMELINE)
    plant_ns = _plant_ns(csv)
    assert set(plant_ns) <= set(times)
    at = np.searchsorted(times, plant_ns)
    from_daemon = estimate[np.searchsorted(estimate_times, plant_ns), 0]
    assert np.all(np.isfinite(from_daemon)) and np.all(np.isfinite(error[at]))
    np.testing.assert_allclose(error[at, 0], from_daemon - csv["body_velocity_m_s"],
                               rtol=0, atol=1e-15, equal_nan=False)
    assert np.max(np.abs(error[at, 0])) < 0.5, "an estimate, not noise"


def test_quarter_car_is_drawn_at_the_display_rate(demo: DemoRun) -> None:
    rows = sum(chunk.num_rows for chunk in RrdReader(str(demo.recording)).stream()
               if chunk.entity_path == "/quarter_car/body" and not chunk.is_static)
    assert 25 <= rows / DURATION_S <= 35, rows


BEFORE_BYTES_PER_S = 490_000
"""The issue's size per simulated second before the chunking work: the 10 s demo's merged
recording, 4.9 MB (5.27 MB re-measured here at commit f0783d8: 0.53 MB/s; a 2 s demo then was
0.83 to 1.41 MB, mean 1.07 MB, its chunk count following the logger's timing)."""


def test_a_2_s_demo_recording_is_compact_and_verified(demo: DemoRun, tmp_path: Path) -> None:
    """Per simulated second, the recording grows by at most 60 % of what it did before: the 2 s
    demo against the session's 1 s demo (same rate and scenario), so the part every file has
    once (blueprint, series styles, footer: about 0.28 MB) is not counted as per second.
    ``rerun rrd verify`` passes and ``rerun rrd stats`` finds it optimized."""
    from tests.telemetry.demo_run import run_demo

    duration_s = 2.0
    completed = run_demo(tmp_path, duration_s=duration_s)
    assert completed.returncode == 0, completed.stderr
    recording = tmp_path / "telemetry.rrd"
    size, shorter = recording.stat().st_size, demo.recording.stat().st_size
    per_second = (size - shorter) / (duration_s - DURATION_S)
    assert 0 < per_second <= 0.60 * BEFORE_BYTES_PER_S, (size, shorter)
    assert size <= 0.60 * BEFORE_BYTES_PER_S * duration_s + 0.35e6, size  # the once-part bounded
    rerun = [sys.executable, "-m", "rerun", "rrd"]
    verify = subprocess.run([*rerun, "verify", str(recording)], capture_output=True, text=True,
                            timeout=120)
    assert verify.returncode == 0 and "unoptimized" not in verify.stdout + verify.stderr
    stats = subprocess.run([*rerun, "stats", str(recording)], capture_output=True, text=True,
                           timeout=120)
    assert stats.returncode == 0, stats.stderr
    assert "Optimization check" in stats.stdout  # the check ran
    assert "unoptimized" not in stats.stdout + stats.stderr
    assert re.search(r"excess:\s+0 chunks", stats.stdout), stats.stdout  # lower bound
