"""The logger process behind a bounded queue: file round trip, an absent viewer, a full queue.

Every network access is to 127.0.0.1; the "absent viewer" is a free loopback port.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneusus_hil.errors import ConfigError
from pneusus_hil.telemetry.channel import TelemetryChannel
from pneusus_hil.telemetry.layout import DAEMON_COLUMNS, EMULATOR_COLUMNS, PLANT_TIMELINE
from pneusus_hil.telemetry.readback import read_scalars
from pneusus_hil.telemetry.sink import (
    SinkSettings,
    display_missing_reason,
    spawn_viewer,
    unreachable_reason,
    viewer_address,
    viewer_url,
)
from pneusus_hil.telemetry.stream import StreamSettings, checked_recording_id, new_recording_id
from tests.telemetry.demo_run import free_loopback_port

RATE_HZ = 500.0


def _rows(count: int) -> np.ndarray:
    rows = np.random.default_rng(3).normal(size=(count, len(EMULATOR_COLUMNS)))
    rows[:, 0] = np.arange(count) / RATE_HZ
    return rows


@pytest.mark.slow
def test_rows_reach_the_file_unchanged(tmp_path: Path) -> None:
    path = tmp_path / "part.rrd"
    channel = TelemetryChannel(SinkSettings("file", path=path),
                               StreamSettings("emulator", RATE_HZ, new_recording_id()))
    rows = _rows(300)
    for row in rows:
        channel.append(row)
    report = channel.close()
    assert report.rows_written == 300 and report.rows_lost == 0
    assert report.line() == f"telemetry: 300 rows to file {path}, none lost"
    times, values = read_scalars(path)["/suspension/emulator"].on(PLANT_TIMELINE)
    np.testing.assert_array_equal(times, np.rint(rows[:, 0] * 1e9).astype(np.int64))
    suspension = [EMULATOR_COLUMNS.index(name)
                  for name in ("relative_suspension_deflection", "relative_tire_force")]
    np.testing.assert_array_equal(values, rows[:, suspension])


@pytest.mark.slow
def test_a_viewer_nobody_listens_on_loses_the_rows_in_one_line() -> None:
    url = viewer_url("127.0.0.1", free_loopback_port())
    channel = TelemetryChannel(SinkSettings("url", url=url),
                               StreamSettings("daemon", RATE_HZ, new_recording_id()))
    for row in range(1000):
        channel.append([float(row)] * len(DAEMON_COLUMNS))
    report = channel.close()
    assert report.rows_recorded == 1000 and report.rows_written == 0
    line = report.line()
    assert "\n" not in line
    assert line.startswith(f"telemetry: 1000 of 1000 rows lost (url {url}: viewer not "
                           "reachable:")
    assert line.endswith("the control loop was not held up")


@pytest.mark.slow
def test_a_full_queue_drops_and_counts_instead_of_waiting(tmp_path: Path) -> None:
    channel = TelemetryChannel(SinkSettings("file", path=tmp_path / "part.rrd"),
                               StreamSettings("emulator", RATE_HZ, new_recording_id()),
                               block_rows=10, queue_blocks=2)
    for row in _rows(5000):  # 500 blocks at once, long before the logger has imported Rerun
        channel.append(row)
    report = channel.close()
    # rows dropped in the loop are the proof that a full pipe refuses instead of waiting (a
    # blocking write would have waited for the logger and dropped none); no wall-clock bound
    assert report.rows_dropped_in_loop > 0
    assert report.rows_written + report.rows_dropped_in_loop == 5000
    assert f"{report.rows_dropped_in_loop} dropped at the full pipe" in report.line()


def test_viewer_urls_and_reachability() -> None:
    assert viewer_address("rerun+http://127.0.0.1:9876/proxy") == ("127.0.0.1", 9876)
    assert viewer_address("rerun://localhost/proxy") == ("localhost", 9876)
    with pytest.raises(ValueError):
        viewer_address("http://127.0.0.1:9876")
    assert unreachable_reason("127.0.0.1", free_loopback_port())


def test_spawning_without_a_display_fails_with_a_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "no display" in display_missing_reason()
    url, reason = spawn_viewer("256MB", free_loopback_port())
    assert url.startswith("rerun+http://127.0.0.1:") and "no display" in reason


def test_recording_ids_and_sink_settings() -> None:
    assert checked_recording_id("--recording-id", "abc-123_X") == "abc-123_X"
    with pytest.raises(ConfigError, match="--recording-id"):
        checked_recording_id("--recording-id", "no spaces")
    with pytest.raises(ValueError):
        SinkSettings("file")
    with pytest.raises(ValueError):
        SinkSettings("carrier-pigeon")
    assert not SinkSettings().enabled
