"""Flood benchmark: does a third client flooding the loopback broker starve the control loop?

Three processes and this one, all on 127.0.0.1:

* the loopback broker as its own process (``python -m pneusus_hil.can.loopback``), so its
  memory can be read from ``/proc/PID/status`` (VmRSS);
* the controller daemon as its own process (``pneusus-hil run``, auto-engage, 500 Hz);
* in this process, a wall-clock paced plant (the emulator's core) on absolute deadlines, as in
  ``benchmarks/realtime_latency.py``: each period it sends the sensor frame and applies the
  valve command that answers it (matched by the echoed sensor counter);
* after a quiet phase, a flooder process sends random 8-byte frames as fast as it can for
  ``--flood-s`` seconds: a share ``--sensor-share`` on the sensor's identifier (random
  payloads), the rest on identifiers of its own (0x600..0x6FF).

With ``--authenticate`` both streams are authenticated (``[security] authenticate_sensor_frames``
and ``authenticate_valve_commands``, the plant sends SensorAuthentication frames and verifies the
commands). ``pneusus-hil run`` does not pass the stream objects to its core yet (that is two lines
in ``daemon/service.py``, see :mod:`pneusus_hil.daemon.frame_authentication`), so for this run
the daemon process is ``pneusus-hil run`` with ``service.DaemonCore`` given them beforehand.

Reported per phase (before, during, after the flood): the share of periods whose answer came in
time and said ACTIVE; the frames flooded; the broker's RSS before, its maximum during and its
value at the end of the after phase; the broker's drop counts when it reports them.

    .venv/bin/python benchmarks/flood.py                      # the defaults: 3 s, 10 s, 5 s
    .venv/bin/python benchmarks/flood.py --sensor-share 0     # flood on foreign identifiers only

This is a measurement, not a test: nothing here asserts a number.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import can

from plant_emulator.core import EmulatorCore
from plant_emulator.frame_security import EmulatorFrameSecurity, open_emulator_streams
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import CommandAuthenticationFrame, DaemonState, ValveCommandFrame
from pneusus_hil.can.secoc import SecOcKey
from pneusus_hil.can.transport import TransportConfig, open_bus
from pneusus_hil.sim.scenario import paper_scenario

FLOOD_SOURCE = """
import os, random, sys, time, can
from pneusus_hil.can.transport import TransportConfig, open_bus
port, duration_s, sensor_share, sensor_id = (int(sys.argv[1]), float(sys.argv[2]),
                                             float(sys.argv[3]), int(sys.argv[4]))
bus = open_bus(TransportConfig(interface="loopback", port=port))
rng = random.Random(7)
print("ready", flush=True)
sys.stdin.readline()
sent = errors = 0
end = time.monotonic() + duration_s
while time.monotonic() < end:
    for _ in range(100):
        arbitration_id = sensor_id if rng.random() < sensor_share else rng.randrange(0x600, 0x700)
        try:
            bus.send(can.Message(arbitration_id=arbitration_id, data=os.urandom(8),
                                 is_extended_id=False))
            sent += 1
        except can.CanError:
            errors += 1
print(sent, errors, flush=True)
bus.shutdown()
"""


STOCK_BROKER_SOURCE = """
import sys
from can_remote import RemoteServer
server = RemoteServer(host="127.0.0.1", port=0, interface="virtual", channel="pneusus-stock")
print(f"stock python-can-remote server (port = {server.server_address[1]})", flush=True)
server.serve_forever()
"""
"""python-can-remote's own server, as the loopback broker was before (``--stock-broker``)."""


DAEMON_WITH_FRAME_AUTHENTICATION = """
import functools, sys
from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec
from pneusus_hil.cli import main
from pneusus_hil.daemon import service
from pneusus_hil.daemon.config import load_daemon_config
from pneusus_hil.daemon.frame_authentication import open_frame_authentication
config = load_daemon_config(sys.argv[1])
codec = Codec.from_dbc(config.daemon.dbc_path or DEFAULT_DBC_PATH)
frames = open_frame_authentication(config.security, codec, config.source)
service.DaemonCore = functools.partial(service.DaemonCore,
                                       sensor_verifier=frames.sensor_verifier,
                                       command_sender=frames.command_sender)
code = main(["run", "--config", sys.argv[1]])
print(f"sensor stream: {frames.sensor_verifier.counts}", flush=True)
sys.exit(code)
"""
"""``pneusus-hil run`` with the stream objects of ``[security]`` (until the service passes them)."""

KEY_HEX = "8c3f0a1e5b7d92c4e6f8a0b2c4d6e8f0"
"""The benchmark's own key (its file is written next to the results, mode 0600)."""


def cpu_s(pid: int) -> float:
    """User plus system CPU time of process ``pid`` in s (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_busy_s() -> float:
    """CPU time all processes of the machine spent busy, in s summed over cores."""
    values = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = values[3] + values[4]  # idle, iowait
    return (sum(values[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def rss_kib(pid: int) -> int:
    """VmRSS of process ``pid`` in KiB (0 when it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def start_broker(options: list[str], stock: bool) -> tuple[subprocess.Popen[str], int]:
    """The broker as its own process on a free port; returns it and the port."""
    command = ([sys.executable, "-c", STOCK_BROKER_SOURCE] if stock else
               [sys.executable, "-m", "pneusus_hil.can.loopback", "--port", "0", *options])
    broker = subprocess.Popen(
        command,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert broker.stdout is not None
    line = broker.stdout.readline()
    port = int(line.split("port = ")[1].rstrip(")\n"))
    return broker, port


def main() -> int:
    """Run the phases and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--before-s", type=float, default=3.0)
    parser.add_argument("--flood-s", type=float, default=10.0)
    parser.add_argument("--after-s", type=float, default=5.0)
    parser.add_argument("--sensor-share", type=float, default=0.5,
                        help="share of flood frames on the sensor identifier (default 0.5)")
    parser.add_argument("--daemon-bus", default="",
                        help="extra TOML lines for the daemon's [bus] table, e.g. "
                             "'receive_filter = false'")
    parser.add_argument("--broker", default="",
                        help="options of the broker process, e.g. '--max-frames-per-s 4504'")
    parser.add_argument("--authenticate", action="store_true",
                        help="authenticated sensor and valve-command streams")
    parser.add_argument("--stock-broker", action="store_true",
                        help="python-can-remote's own server, as before this benchmark")
    parser.add_argument("--no-plant-filter", action="store_true",
                        help="the plant receives every frame (default: only valve commands)")
    parser.add_argument("--label", default="", help="a label for the JSON result")
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks"))
    arguments = parser.parse_args()
    arguments.out.mkdir(parents=True, exist_ok=True)
    codec = Codec.from_dbc()
    sensor_id = codec.spec_for_id(0x100)
    assert sensor_id is not None
    broker, port = start_broker(arguments.broker.split(), arguments.stock_broker)
    config = arguments.out / "flood_daemon.toml"
    security = ""
    key = None
    if arguments.authenticate:
        key = SecOcKey(bytes.fromhex(KEY_HEX))
        key_path = arguments.out / "flood.key"
        key_path.write_text(KEY_HEX + "\n")
        key_path.chmod(0o600)
        for name in ("flood_request.json", "flood_sensor.json"):
            (arguments.out / name).unlink(missing_ok=True)
        security = ('[security]\nkey_path = "flood.key"\nfreshness_path = "flood_request.json"\n'
                    'frame_freshness_path = "flood_sensor.json"\n'
                    'authenticate_sensor_frames = true\nauthenticate_valve_commands = true\n')
    config.write_text(
        f'[bus]\ninterface = "loopback"\nport = {port}\n{arguments.daemon_bus}\n'
        f'[daemon]\ncontroller = "proposed"\nrate_hz = {int(arguments.rate_hz)}\n'
        f'auto_engage = true\n{security}'
    )
    command = (["-c", DAEMON_WITH_FRAME_AUTHENTICATION, str(config)] if arguments.authenticate
               else ["-m", "pneusus_hil.cli", "run", "--config", str(config)])
    daemon = subprocess.Popen(
        [sys.executable, *command], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    flooder = subprocess.Popen(
        [sys.executable, "-c", FLOOD_SOURCE, str(port), str(arguments.flood_s),
         str(arguments.sensor_share), str(sensor_id.arbitration_id)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    assert flooder.stdout is not None and flooder.stdin is not None
    assert flooder.stdout.readline().strip() == "ready"
    try:
        processes = {"broker": broker.pid, "daemon": daemon.pid, "flooder": flooder.pid,
                     "plant (this process)": os.getpid()}
        result = run_plant(arguments, codec, port, broker.pid, flooder, key, processes)
    finally:
        daemon.terminate()
        daemon_out, daemon_err = daemon.communicate(timeout=20)
        flooder.kill()
        broker.terminate()
        broker_out, _ = broker.communicate(timeout=10)
    result["daemon"] = daemon_out.strip()
    result["daemon_errors"] = daemon_err.strip()[-2000:]
    result["broker"] = broker_out.strip()
    result["label"] = arguments.label
    result["sensor_share"] = arguments.sensor_share
    result["options"] = {"daemon_bus": arguments.daemon_bus, "broker": arguments.broker,
                         "stock_broker": arguments.stock_broker,
                         "plant_filter": not arguments.no_plant_filter}
    name = f"flood-{arguments.label or 'run'}".replace(" ", "_").replace("/", "_")
    (arguments.out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"flood benchmark{' (' + arguments.label + ')' if arguments.label else ''}: "
          f"{arguments.rate_hz:g} Hz, flood {arguments.flood_s:g} s, "
          f"{100 * arguments.sensor_share:g} % of the flood on the sensor identifier")
    print("| phase | periods | answered | ACTIVE | share ACTIVE |")
    print("|---|---:|---:|---:|---:|")
    for phase in ("before", "flood", "after"):
        row = result["phases"][phase]
        print(f"| {phase} | {row['periods']} | {row['answered']} | {row['active']} | "
              f"{100 * row['active_share']:.1f} % |")
    print("CPU % of one core per phase: " + "; ".join(
        f"{phase}: " + ", ".join(f"{name} {value:.0f}" for name, value in row.items())
        for phase, row in result["cpu_percent"].items()))
    memory = result["broker_rss_kib"]
    print(f"frames flooded: {result['flooded']} ({result['flood_errors']} send errors)")
    print(f"broker RSS: before {memory['before'] / 1024:.1f} MB, max during "
          f"{memory['max_during'] / 1024:.1f} MB, after {memory['after'] / 1024:.1f} MB "
          f"(back within 10 MB: {memory['after'] - memory['before'] <= 10 * 1024})")
    print(f"daemon: {result['daemon']}")
    if result["broker"]:
        print(f"broker: {result['broker']}")
    return 0


def run_plant(arguments: argparse.Namespace, codec: Codec, port: int, broker_pid: int,
              flooder: subprocess.Popen[str], key: SecOcKey | None,
              processes: dict[str, int]) -> dict:
    """The paced plant through the three phases; the flood starts at the second."""
    packer = FramePacker(codec)
    rate_hz = arguments.rate_hz
    period_s = 1.0 / rate_hz
    total_s = arguments.before_s + arguments.flood_s + arguments.after_s

    def new_core() -> EmulatorCore:
        sender = verifier = None
        if key is not None:
            sender, verifier = open_emulator_streams(EmulatorFrameSecurity(key), codec)
        return EmulatorCore(paper_scenario(), period_s, codec, duration_s=total_s + 60.0,
                            sensor_sender=sender, command_verifier=verifier)

    def publish() -> can.Message:
        message = packer.pack(core.sensor_frame())
        bus.send(message)
        authentication = core.authenticate_sensor(message.data)
        if authentication is not None:
            bus.send(packer.pack(authentication))
        return message

    core = new_core()
    receive = None if arguments.no_plant_filter else (ValveCommandFrame,
                                                       CommandAuthenticationFrame)
    bus = open_bus(TransportConfig(interface="loopback", port=port, receive_frames=receive))
    # Warm-up: until the daemon answers ACTIVE (at most 20 s), not counted.
    origin = time.monotonic()  # the monitor's time base
    warm_up_end = origin + 20.0
    engaged = False
    while not engaged and time.monotonic() < warm_up_end:
        publish()
        reply_end = time.monotonic() + period_s
        while (remaining := reply_end - time.monotonic()) > 0:
            reply = bus.recv(timeout=remaining)
            if reply is not None:
                frame = core.on_command_data(time.monotonic() - origin,
                                             reply.arbitration_id, reply.data)
                engaged = engaged or (frame is not None
                                      and frame.daemon_state == DaemonState.ACTIVE)
        core.discard_pending()
    phases = {name: {"periods": 0, "answered": 0, "active": 0}
              for name in ("before", "flood", "after")}
    rss = {"before": rss_kib(broker_pid), "max_during": 0, "after": 0}
    flood_start_s = arguments.before_s
    flood_end_s = flood_start_s + arguments.flood_s
    start = time.monotonic()
    deadline = start
    flood_started = False
    periods = round(total_s * rate_hz)
    cpu: dict[str, dict[str, float]] = {}
    marks: dict[str, tuple[float, dict[str, float], float]] = {}

    def mark(phase: str) -> None:
        marks[phase] = (time.monotonic(), {name: cpu_s(pid) for name, pid in processes.items()},
                        machine_busy_s())

    current = None
    for index in range(periods):
        elapsed_s = index * period_s
        phase = ("before" if elapsed_s < flood_start_s
                 else "flood" if elapsed_s < flood_end_s else "after")
        if phase != current:
            mark(phase)
            current = phase
        if phase == "flood" and not flood_started:
            rss["before"] = rss_kib(broker_pid)
            assert flooder.stdin is not None
            flooder.stdin.write("go\n")
            flooder.stdin.flush()
            flood_started = True
        if index % 125 == 0 and phase != "before":
            value = rss_kib(broker_pid)
            if phase == "flood" or elapsed_s < flood_end_s + 1.0:
                rss["max_during"] = max(rss["max_during"], value)
        while (now := time.monotonic()) < deadline:
            time.sleep(max(0.0, min(deadline - now - 2e-4, 1e-3)))
        message = publish()
        counter = message.data[1] & 0x0F
        state = None
        next_deadline = deadline + period_s
        while state is None and (remaining := next_deadline - time.monotonic()) > 0:
            reply = bus.recv(timeout=remaining)
            if reply is None:
                continue
            frame = core.on_command_data(time.monotonic() - origin, reply.arbitration_id,
                                         reply.data)
            if frame is not None and frame.sensor_counter == counter:
                state = frame.daemon_state
        row = phases[phase]
        row["periods"] += 1
        row["answered"] += state is not None
        row["active"] += state == DaemonState.ACTIVE
        core.advance()
        if core.finished:  # the plant diverged after a SAFE episode: a fresh plant
            core = new_core()
        deadline = next_deadline
    rss["after"] = rss_kib(broker_pid)
    mark("end")
    names = ["before", "flood", "after", "end"]
    for phase, following in itertools.pairwise(names):
        (t0, used0, busy0), (t1, used1, busy1) = marks[phase], marks[following]
        wall = max(t1 - t0, 1e-9)
        cpu[phase] = {name: 100 * (used1[name] - used0[name]) / wall for name in processes}
        cpu[phase]["machine (of 200)"] = 100 * (busy1 - busy0) / wall
    bus.shutdown()
    assert flooder.stdout is not None
    flooded, errors = (int(value) for value in flooder.stdout.readline().split())
    for row in phases.values():
        row["active_share"] = row["active"] / row["periods"] if row["periods"] else 0.0
    verifier = core.command_verifier
    return {"rate_hz": rate_hz, "phases": phases, "flooded": flooded, "flood_errors": errors,
            "broker_rss_kib": rss, "warm_up_engaged": engaged, "cpu_percent": cpu,
            "plant_command_verifier": None if verifier is None else vars(verifier.counts)}


if __name__ == "__main__":
    sys.exit(main())
