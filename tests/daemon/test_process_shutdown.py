"""The daemon process on the loopback broker (127.0.0.1): SIGTERM and SIGINT end with a 0 V SAFE
command and exit 0 / 130, and a broker that dies and comes back is reconnected.

The plant is the emulator's real-time loop in a thread of this process; the daemon is
``pneusus-hil run`` in a process of its own (signals need one), its candump log is what it put on
the bus. Every wait is bounded; nothing here measures time.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.service import ServiceSettings, run_realtime
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import DaemonState, ValveCommandFrame
from pneusus_hil.can.loopback import LoopbackBroker
from pneusus_hil.can.transport import TransportConfig, open_bus
from pneusus_hil.sim.scenario import paper_scenario

pytestmark = [
    pytest.mark.slow,  # processes
    # The test's own plant client, cut off with the broker, fails to close its socket again
    # when it is garbage-collected (python-can-remote); that is not the daemon's output.
    pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning"),
]

CODEC = Codec.from_dbc()
WAIT_S = 20.0


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _wait_for(condition: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


class Plant(threading.Thread):
    """The emulator's real-time loop on the loopback broker until stopped."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.bus = open_bus(TransportConfig(interface="loopback", port=port))
        self.core = EmulatorCore(paper_scenario(), 0.002, CODEC, duration_s=60.0)
        self.stop = threading.Event()

    def run(self) -> None:
        with contextlib.suppress(Exception):  # the broker went away under us: the run ends
            run_realtime(self.core, self.bus, ServiceSettings(
                mode="realtime", preroll_timeout_s=10.0, peer_timeout_s=0.0), stop=self.stop)

    def engaged(self) -> bool:
        latest = self.core.latest_command
        return latest is not None and latest.daemon_state == DaemonState.ACTIVE

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=5.0)
        with contextlib.suppress(Exception):
            self.bus.shutdown()


def _start_daemon(tmp_path: Path, port: int) -> tuple[subprocess.Popen[str], Path, Path]:
    log = tmp_path / "bus.log"
    stderr = tmp_path / "daemon.err"
    config = tmp_path / "daemon.toml"
    config.write_text(f'[bus]\ninterface = "loopback"\nport = {port}\n'
                      '[daemon]\nauto_engage = true\n'
                      f'[log]\ncandump = "{log}"\n')
    process = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.cli", "run", "--config", str(config)],
        stdout=subprocess.PIPE, stderr=stderr.open("w"), text=True)
    return process, log, stderr


def _last_command(log: Path) -> ValveCommandFrame:
    commands = [CODEC.decode(message.arbitration_id, bytes(message.data))
                for message in can.LogReader(log) if message.arbitration_id == 0x110]
    return commands[-1]


@pytest.fixture
def broker() -> Iterator[LoopbackBroker]:
    with LoopbackBroker.start("127.0.0.1", 0) as running:
        yield running


@pytest.mark.parametrize(("signal_number", "exit_code"),
                         [(signal.SIGTERM, 0), (signal.SIGINT, 130)])
def test_a_signal_ends_with_a_0_v_safe_command_and_the_documented_exit_code(
        tmp_path: Path, broker: LoopbackBroker, signal_number: int, exit_code: int) -> None:
    daemon, log, stderr = _start_daemon(tmp_path, broker.port)
    plant = Plant(broker.port)
    try:
        plant.start()
        _wait_for(plant.engaged, "the daemon to engage")
        daemon.send_signal(signal_number)
        stdout, _ = daemon.communicate(timeout=WAIT_S)
    finally:
        plant.close()
        if daemon.poll() is None:
            daemon.kill()
    assert daemon.returncode == exit_code, stderr.read_text()
    assert "daemon stopped:" in stdout
    last = _last_command(log)
    assert last.valve_voltage_v == 0.0 and last.daemon_state == DaemonState.SAFE
    assert log.read_bytes().endswith(b"\n")
    assert stderr.read_text() == ""


def test_a_broker_that_dies_and_comes_back_is_reconnected(tmp_path: Path) -> None:
    port = _free_port()

    def start_broker() -> subprocess.Popen[bytes]:
        process = subprocess.Popen([sys.executable, "-m", "pneusus_hil.can.loopback",
                                    "--port", str(port)], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
        _wait_for(lambda: _listening(port), "the broker to listen")
        return process

    broker = start_broker()
    daemon, log, stderr = _start_daemon(tmp_path, port)
    plant = Plant(port)
    try:
        plant.start()
        _wait_for(plant.engaged, "the daemon to engage")
        broker.kill()
        broker.wait()
        _wait_for(lambda: "lost" in stderr.read_text(), "the daemon to report the loss")
        assert daemon.poll() is None, "the daemon must survive a lost broker"
        plant.close()
        broker = start_broker()
        _wait_for(lambda: "back after" in stderr.read_text(), "the daemon to reconnect")
        plant = Plant(port)
        plant.start()
        _wait_for(plant.engaged, "the daemon to engage again")
        daemon.send_signal(signal.SIGTERM)
        stdout, _ = daemon.communicate(timeout=WAIT_S)
    finally:
        plant.close()
        if daemon.poll() is None:
            daemon.kill()
        broker.kill()
    assert daemon.returncode == 0
    assert "1 reconnections" in stdout
    lines = stderr.read_text().splitlines()
    assert len([line for line in lines if "lost" in line]) == 1
    assert all(line.startswith("pneusus-hil: ") for line in lines), lines  # no traceback
    last = _last_command(log)
    assert last.valve_voltage_v == 0.0 and last.daemon_state == DaemonState.SAFE


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


@pytest.mark.parametrize("command", [["pneusus_hil.cli", "run", "--config", "CONFIG"],
                                     ["pneusus_hil.cli.emulator", "--interface", "loopback",
                                      "--port", "PORT"]])
def test_a_port_held_by_something_else_is_one_line_not_a_hang(
        tmp_path: Path, command: list[str]) -> None:
    with socket.socket() as silent:  # accepts connections, never answers: not a broker
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        port = silent.getsockname()[1]
        config = tmp_path / "daemon.toml"
        config.write_text(f'[bus]\ninterface = "loopback"\nport = {port}\n')
        argv = [part.replace("CONFIG", str(config)).replace("PORT", str(port))
                for part in command]
        result = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True,
                                timeout=WAIT_S, cwd=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "did not answer within 5 s" in lines[0], result.stderr


def test_a_signal_is_honoured_while_connecting(tmp_path: Path) -> None:
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        config = tmp_path / "daemon.toml"
        config.write_text(f'[bus]\ninterface = "loopback"\nport = {silent.getsockname()[1]}\n')
        daemon = subprocess.Popen(
            [sys.executable, "-m", "pneusus_hil.cli", "run", "--config", str(config)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        silent.settimeout(WAIT_S)
        connection, _ = silent.accept()  # the daemon is connecting (its handlers are set)
        daemon.send_signal(signal.SIGTERM)
        daemon.communicate(timeout=WAIT_S)
        connection.close()
    assert daemon.returncode == 0
