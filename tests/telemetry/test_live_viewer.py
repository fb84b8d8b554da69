"""The url sink against a live Rerun gRPC server on 127.0.0.1 (``rerun --serve-grpc``, no
window): rows arrive; a server that dies mid-run costs rows, never the appending loop."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pytest

from pneusus_hil.telemetry.channel import TelemetryChannel
from pneusus_hil.telemetry.layout import DAEMON_COLUMNS
from pneusus_hil.telemetry.sink import (
    SinkSettings,
    unreachable_reason,
    viewer_binary,
    viewer_url,
)
from pneusus_hil.telemetry.stream import StreamSettings, new_recording_id
from tests.telemetry.demo_run import free_loopback_port

pytestmark = pytest.mark.slow  # closed-loop runs of seconds or processes

START_TIMEOUT_S = 20.0
RATE_HZ = 1000.0


@pytest.fixture
def server() -> Iterator[tuple[subprocess.Popen[bytes], str]]:
    port = free_loopback_port()
    process = subprocess.Popen(
        [str(viewer_binary()), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
         "--server-memory-limit", "64MB"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while unreachable_reason("127.0.0.1", port):
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.skip("rerun --serve-grpc did not start here")
            time.sleep(0.1)
        yield process, viewer_url("127.0.0.1", port)
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _channel(url: str) -> TelemetryChannel:
    channel = TelemetryChannel(SinkSettings("url", url=url),
                               StreamSettings("daemon", RATE_HZ, new_recording_id()))
    assert channel.wait_ready()
    return channel


def _row(step: int) -> np.ndarray:
    row = np.zeros(len(DAEMON_COLUMNS))
    row[0] = row[1] = step / RATE_HZ
    return row


def test_rows_reach_a_live_server(server: tuple[subprocess.Popen[bytes], str]) -> None:
    _, url = server
    channel = _channel(url)
    for step in range(2000):
        channel.append(_row(step))
    report = channel.close()
    assert report.rows_written == 2000 and report.rows_lost == 0, report.line()


def test_a_server_that_dies_mid_run_loses_rows_and_says_so(
        server: tuple[subprocess.Popen[bytes], str]) -> None:
    process, url = server
    channel = _channel(url)
    for step in range(3000):  # 3 s at 1 kHz; the server dies after 1 s
        if step == 1000:
            process.kill()
            process.wait()
        channel.append(_row(step))
        time.sleep(0.001)
    report = channel.close()
    assert 0 < report.rows_lost < 3000
    assert "the viewer went away after" in report.line(), report.line()
