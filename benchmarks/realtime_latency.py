"""Real-time benchmark of the HIL loop: sensor-to-command latency, period jitter, overruns.

Runs the controller daemon (``--controller``, default ``proposed_road``) as its own process on
the loopback CAN broker, and in this process a wall-clock paced plant (the emulator's core) at
the control rate with absolute deadlines: each period it sends the sensor frame, waits for the
command that answers it (by its echoed sensor counter) and applies it. Then, on the same broker
in the same run, a bare python-can echo process answers pings at the same rate: the floor that
the bus and python-can alone give.

    .venv/bin/python benchmarks/realtime_latency.py --duration-s 60 --rate-hz 500

The broker runs as its own process (``--broker thread``: in this process, as before; its
threads then wait for the GIL behind the plant's integration). ``--daemon`` adds lines to the
daemon's ``[daemon]`` table, e.g. ``--daemon 'bridge_limit_periods = 0'``. Reported: the
daemon's re-engagements per minute (engagements after the first) and SAFE episodes by cause,
latency p50/p99 against the echo's round trip (and their ratio), period jitter p99, overruns,
the daemon's handling p50 (its own histogram), and the load average before and after.
Latency and round trip end when ``recv`` returns the answer, before the plant decodes and
applies it. ``--daemon-cpu N`` pins the daemon (and later the echo) to CPU N and the plant and
the broker to the other CPUs, as ``CPUAffinity=`` in the service unit would on the ECU.

Prints a table and writes JSON next to it (``--out``). All traffic stays on 127.0.0.1. This is
a measurement, not a test: nothing here asserts a number.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np

from plant_emulator.core import EmulatorCore
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import ValveCommandFrame
from pneusus_hil.can.loopback import LoopbackBroker
from pneusus_hil.can.transport import TransportConfig, open_bus
from pneusus_hil.sim.scenario import (
    daemon_height_noise_tables,
    daemon_static_pressure_table,
    paper_scenario,
    with_plant_model,
)

PING_ID = 0x7A0
PONG_ID = 0x7A1

ECHO_SOURCE = f"""
import sys, can
from pneusus_hil.can.transport import TransportConfig, open_bus
bus = open_bus(TransportConfig(interface="loopback", port=int(sys.argv[1])))
print("ready", flush=True)
while True:
    message = bus.recv(timeout=2.0)
    if message is None:
        break
    if message.arbitration_id == {PING_ID}:
        bus.send(can.Message(arbitration_id={PONG_ID}, data=message.data, is_extended_id=False))
bus.shutdown()
"""


def percentiles_ms(samples_s: list[float]) -> dict[str, float]:
    """p50, p99 and max of ``samples_s`` in ms (NaN when empty)."""
    if not samples_s:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    values = np.asarray(samples_s) * 1e3
    return {
        "p50_ms": float(np.percentile(values, 50)),
        "p99_ms": float(np.percentile(values, 99)),
        "max_ms": float(values.max()),
    }


def pinned_to(cpus: set[int] | None) -> Callable[[], None] | None:
    """A ``preexec_fn`` that pins a child process to ``cpus`` (``None``: not pinned)."""
    if cpus is None:
        return None
    return lambda: os.sched_setaffinity(0, cpus)


def run_control_loop(port: int, rate_hz: float, duration_s: float, out_dir: Path,
                     controller: str = "proposed_road", daemon_lines: str = "",
                     plant: str = "paper", answer_cpus: set[int] | None = None) -> dict:
    """Daemon process + paced plant (the paper scenario on ``plant``); returns latency, jitter
    and the daemon's counts."""
    scenario = with_plant_model(paper_scenario(), plant)
    config = out_dir / "daemon.toml"
    config.write_text(
        f'[bus]\ninterface = "loopback"\nport = {port}\n\n'
        f'[daemon]\ncontroller = "{controller}"\nrate_hz = {int(rate_hz)}\nauto_engage = true\n'
        f"{daemon_lines}\n" + daemon_static_pressure_table(scenario) + "\n"
        + daemon_height_noise_tables(scenario)
    )
    daemon = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.cli", "run", "--config", str(config)],
        preexec_fn=pinned_to(answer_cpus),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    codec = Codec.from_dbc()
    packer = FramePacker(codec)
    period_s = 1.0 / rate_hz
    core = EmulatorCore(scenario, period_s, codec, duration_s=duration_s + 5.0)
    bus = open_bus(TransportConfig(interface="loopback", port=port))
    command_id = codec.spec(ValveCommandFrame).arbitration_id
    latencies_s: list[float] = []
    jitters_s: list[float] = []
    missed = 0
    plant_restarts = 0
    time.sleep(1.5)  # let the daemon connect to the broker
    gc.collect()
    gc.freeze()  # as the emulator does: no full collection of the start-up objects in the loop
    start = time.monotonic()
    deadline = start
    periods = round(duration_s * rate_hz)
    for _ in range(periods):
        while (now := time.monotonic()) < deadline:
            time.sleep(max(0.0, min(deadline - now - 2e-4, 1e-3)))
        message = packer.pack(core.sensor_frame())
        sent = time.monotonic()
        jitters_s.append(sent - deadline)
        bus.send(message)
        counter = message.data[1] & 0x0F
        answered = False
        next_deadline = deadline + period_s
        # Receive until the period ends (not only until the answer): every command is given to
        # the core in its own period, and the first one that echoes this frame's counter is the
        # answer whose latency counts.
        while (remaining := next_deadline - time.monotonic()) > 0:
            reply = bus.recv(timeout=remaining)
            received = time.monotonic()  # the latency ends here, before the plant's own work
            if reply is None or reply.arbitration_id != command_id:
                continue
            frame = core.on_command_data(received - start, reply.arbitration_id, reply.data)
            if not answered and frame is not None and frame.sensor_counter == counter:
                latencies_s.append(received - sent)
                answered = True
        missed += not answered
        core.advance()
        if core.finished:  # the plant diverged (after a SAFE episode): start a fresh one
            plant_restarts += 1
            core = EmulatorCore(scenario, period_s, codec, duration_s=duration_s + 5.0)
        deadline = next_deadline
    bus.shutdown()
    daemon.terminate()
    daemon_out, _ = daemon.communicate(timeout=10)
    return {
        "periods": periods,
        "answered": len(latencies_s),
        "missed": missed,
        "plant_restarts": plant_restarts,
        "latency": percentiles_ms(latencies_s),
        "latency_samples_ms": [round(1e3 * value, 4) for value in latencies_s[:2000]],
        "period_jitter": percentiles_ms([abs(j) for j in jitters_s]),
        "daemon": daemon_out.strip(),
        **daemon_counts(daemon_out, duration_s),
    }


def daemon_counts(text: str, duration_s: float) -> dict:
    """The daemon's summary lines as numbers: engagements, re-engagements per minute,
    overruns, SAFE episodes, held and bridged periods, handling p50/p99/max in us."""
    def number(pattern: str) -> float:
        found = re.search(pattern, text)
        return float(found.group(1)) if found else float("nan")

    engagements = number(r"(\d+) engagements")
    handling = re.search(r"handling p50 (\d+) us, p99 (\d+) us, max (\d+) us", text)
    safe = re.search(r"SAFE episodes: (\d+) \(([^)]*)\)", text)
    return {
        "engagements": engagements,
        "reengagements_per_min": max(engagements - 1.0, 0.0) / (duration_s / 60.0),
        "overruns": number(r"(\d+) overruns"),
        "safe_episodes": int(safe.group(1)) if safe else 0,
        "safe_causes": safe.group(2) if safe else "",
        # The daemon prints its degraded-operation line only when it held a period: none is 0.
        "bridged_periods": number(r"(\d+) periods bridged") if "degraded operation" in text
        else 0.0,
        "handling_us": {"p50": float(handling.group(1)), "p99": float(handling.group(2)),
                        "max": float(handling.group(3))} if handling else {},
    }


def run_echo(port: int, rate_hz: float, duration_s: float,
             answer_cpus: set[int] | None = None) -> dict:
    """Bare python-can ping/pong through the same broker at the same rate (the echo process
    on ``answer_cpus``, as the daemon was)."""
    echo = subprocess.Popen(
        [sys.executable, "-c", ECHO_SOURCE, str(port)], stdout=subprocess.PIPE, text=True,
        preexec_fn=pinned_to(answer_cpus),
    )
    assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
    bus = open_bus(TransportConfig(interface="loopback", port=port))
    period_s = 1.0 / rate_hz
    round_trips_s: list[float] = []
    deadline = time.monotonic()
    for index in range(round(duration_s * rate_hz)):
        while (now := time.monotonic()) < deadline:
            time.sleep(max(0.0, min(deadline - now - 2e-4, 1e-3)))
        payload = index.to_bytes(4, "little")
        sent = time.monotonic()
        bus.send(can.Message(arbitration_id=PING_ID, data=payload, is_extended_id=False))
        deadline += period_s
        while (remaining := deadline - time.monotonic()) > 0:
            reply = bus.recv(timeout=remaining)
            received = time.monotonic()
            if (
                reply is not None
                and reply.arbitration_id == PONG_ID
                and bytes(reply.data) == payload
            ):
                round_trips_s.append(received - sent)
                break
    bus.shutdown()
    echo.wait(timeout=10)
    return {"pings": round(duration_s * rate_hz), "answered": len(round_trips_s),
            "round_trip": percentiles_ms(round_trips_s)}  # fmt: skip


@contextmanager
def broker_on_free_port(kind: str) -> Iterator[int]:
    """A loopback broker on a free port, as its own process (``process``) or a thread here."""
    if kind == "thread":
        with LoopbackBroker.start("127.0.0.1", 0) as broker:
            yield broker.port
        return
    broker_process = subprocess.Popen(
        [sys.executable, "-m", "pneusus_hil.can.loopback", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert broker_process.stdout is not None
        line = broker_process.stdout.readline()
        yield int(line.split("port = ")[1].rstrip(")\n"))
    finally:
        broker_process.terminate()
        broker_process.communicate(timeout=10)


def load_average() -> str:
    """The 1, 5 and 15 min load averages, as ``uptime`` prints them."""
    return ", ".join(f"{value:.2f}" for value in os.getloadavg())


def main() -> int:
    """Run both phases and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--controller", default="proposed_road")
    parser.add_argument("--broker", choices=("process", "thread"), default="process")
    parser.add_argument("--daemon", default="", help="extra lines of the daemon's [daemon] table")
    parser.add_argument("--plant", default="paper", choices=("paper", "physical"),
                        help="the emulator's plant (the daemon gets the corner's static-pressure "
                        "reference on the physical one)")
    parser.add_argument("--daemon-cpu", type=int, default=None,
                        help="pin the daemon (and then the echo) to this CPU and this process and "
                        "the broker to the others, as CPUAffinity= would on the ECU")
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks"))
    arguments = parser.parse_args()
    arguments.out.mkdir(parents=True, exist_ok=True)
    answer_cpus = None
    if arguments.daemon_cpu is not None:
        available = os.sched_getaffinity(0)
        answer_cpus = {arguments.daemon_cpu}
        if arguments.daemon_cpu not in available or len(available) < 2:
            parser.error(f"--daemon-cpu {arguments.daemon_cpu}: choose one of "
                         f"{sorted(available)}, and leave at least one CPU to the plant")
        os.sched_setaffinity(0, available - answer_cpus)  # the broker inherits it
    load_before = load_average()
    with broker_on_free_port(arguments.broker) as port:
        loop = run_control_loop(port, arguments.rate_hz, arguments.duration_s, arguments.out,
                                arguments.controller, arguments.daemon.replace("\\n", "\n"),
                                arguments.plant, answer_cpus)
        echo = run_echo(port, arguments.rate_hz, arguments.duration_s, answer_cpus)
    load_after = load_average()
    lat, jit, rt = loop["latency"], loop["period_jitter"], echo["round_trip"]
    result = {"rate_hz": arguments.rate_hz, "duration_s": arguments.duration_s,
              "controller": arguments.controller, "broker": arguments.broker,
              "plant": arguments.plant, "daemon_cpu": arguments.daemon_cpu,
              "daemon_options": arguments.daemon, "load_before": load_before,
              "load_after": load_after, "latency_ratio_p50": lat["p50_ms"] / rt["p50_ms"],
              "control_loop": loop, "bare_echo": echo}  # fmt: skip
    name = f"realtime_latency_{arguments.rate_hz:g}hz.json"
    (arguments.out / name).write_text(json.dumps(result, indent=2) + "\n")
    print(f"real time, {arguments.rate_hz:g} Hz, {arguments.duration_s:g} s, "
          f"{arguments.controller}, loopback broker ({arguments.broker}), daemon on CPU "
          f"{'any' if arguments.daemon_cpu is None else arguments.daemon_cpu}; load average "
          f"{load_before} before, {load_after} after")
    print("| measure | p50 ms | p99 ms | max ms |")
    print("|---|---:|---:|---:|")
    for label, row in (
        ("sensor-to-command latency (daemon)", lat),
        ("bare python-can echo round trip", rt),
        ("period jitter of the paced sender", jit),
    ):
        print(f"| {label} | {row['p50_ms']:.3f} | {row['p99_ms']:.3f} | {row['max_ms']:.3f} |")
    handling = loop["handling_us"]
    print(
        f"latency p50 / echo p50 {result['latency_ratio_p50']:.2f}; daemon handling p50 "
        f"{handling.get('p50', float('nan')):.0f} us, p99 {handling.get('p99', float('nan')):.0f}"
        f" us; overruns {loop['overruns']:.0f}; re-engagements {loop['reengagements_per_min']:.1f}"
        f" per minute; SAFE episodes {loop['safe_episodes']} ({loop['safe_causes']}); "
        f"bridged periods {loop['bridged_periods']:.0f}"
    )
    print(
        f"periods {loop['periods']}, answered {loop['answered']}, missed {loop['missed']}, "
        f"plant restarts {loop['plant_restarts']}; echo answered {echo['answered']}/{echo['pings']}"
    )
    print(f"daemon: {loop['daemon']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
