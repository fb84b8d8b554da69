"""Telemetry cost per control step (on vs off) and loop jitter with telemetry on.

Run from the repository root::

    .venv/bin/python benchmarks/telemetry_cost.py                 # about a minute
    .venv/bin/python benchmarks/telemetry_cost.py --rate-hz 1000 --duration-s 10 --demo-runs 5
    .venv/bin/python benchmarks/telemetry_cost.py --fifo-priority 50   # as the systemd unit

Three parts, each with telemetry off, on with a file sink, and on with a viewer URL nobody
listens on (a free 127.0.0.1 port; all traffic stays on loopback):

1. **Cost per control step**: a fresh daemon core replays recorded sensor frames of the paper
   scenario (lock-step closed loop, generated first) as fast as it can; the probe call
   (:class:`pneusus_hil.telemetry.probes.DaemonProbe`) is timed on its own and together with
   the control step.
2. **Loop jitter**: the same steps paced in real time on absolute deadlines (``time.sleep``);
   jitter is how late each period starts, handling is step plus probe, an overrun a period
   whose lateness plus handling exceeds the period.
3. **Demo runs** (``--demo-runs``): ``pneusus-hil demo`` with each sink, the daemon's own
   handling-time percentiles as it prints them.

Each probe is opened the way the daemon opens it (it returns once its logger has imported
Rerun and opened the sink). Variants are interleaved over ``--rounds`` rounds and the median
of each statistic is shown. Times are in µs; the tables are Markdown for the README.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from plant_emulator.core import EmulatorCore
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import DaemonState, SensorFrame, ValveCommandFrame
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.state_machine import StateMachineSettings
from pneusus_hil.sim.scenario import paper_scenario
from pneusus_hil.telemetry.probes import DaemonProbe
from pneusus_hil.telemetry.sink import SinkSettings, viewer_url
from pneusus_hil.telemetry.stream import new_recording_id

VARIANTS = ("off", "file", "absent viewer")


@dataclass(frozen=True)
class Frames:
    """Recorded sensor frames of a closed loop: core times (s) and payloads."""

    times_s: list[float]
    payloads: list[bytes]
    sensor_id: int


def record_frames(rate_hz: float, duration_s: float, codec: Codec) -> Frames:
    """Sensor frames of a lock-step closed loop (pre-roll until ACTIVE, then the scenario)."""
    period_s = 1.0 / rate_hz
    plant = EmulatorCore(paper_scenario(), period_s, codec, duration_s=duration_s)
    core = DaemonCore(_settings(rate_hz), codec)
    sensor_packer, command_packer = FramePacker(codec), FramePacker(codec)
    times, payloads = [], []
    sensor_id = codec.spec(SensorFrame).arbitration_id
    engaged = False
    while not plant.finished:
        message = sensor_packer.pack(plant.sensor_frame())
        t_s = (len(times) + 1) * period_s
        times.append(t_s)
        payloads.append(bytes(message.data))
        out = core.iterate(t_s, message)
        for frame in out:
            if isinstance(frame, ValveCommandFrame):
                packed = command_packer.pack(frame)
                plant.on_command_data(plant.t_s, packed.arbitration_id, packed.data)
                engaged = engaged or frame.daemon_state == DaemonState.ACTIVE
        if engaged:
            plant.advance()
        else:
            plant.discard_pending()
    return Frames(times, payloads, sensor_id)


def _settings(rate_hz: float) -> CoreSettings:
    return CoreSettings(rate_hz=rate_hz, state_machine=StateMachineSettings(auto_engage=True))


def _probe(variant: str, rate_hz: float, directory: Path) -> DaemonProbe | None:
    if variant == "off":
        return None
    if variant == "file":
        sink = SinkSettings("file", path=directory / f"bench-{time.monotonic_ns()}.rrd")
    else:
        sink = SinkSettings("url", url=viewer_url("127.0.0.1", _free_port()))
    return DaemonProbe.open(sink, new_recording_id(), True, rate_hz,
                            ControllerParameters().desired_height_m)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _percentiles_us(values_s: list[float]) -> tuple[float, float, float]:
    array = 1e6 * np.asarray(values_s)
    return float(np.median(array)), float(np.percentile(array, 99)), float(array.max())


def _run_steps(frames: Frames, rate_hz: float, probe: DaemonProbe | None,
               pace: Callable[[int], float] | None) -> dict[str, list[float]]:
    """Step a fresh core over ``frames``; ``pace(k)`` waits for period k, returns lateness."""
    core = DaemonCore(_settings(rate_hz), Codec.from_dbc())
    timings: dict[str, list[float]] = {"step": [], "probe": [], "handling": [], "late": []}
    for index, (t_s, payload) in enumerate(zip(frames.times_s, frames.payloads, strict=True)):
        if pace is not None:
            timings["late"].append(pace(index))
        message = can.Message(arbitration_id=frames.sensor_id, data=payload)
        started = time.perf_counter()
        out = core.iterate(t_s, message)
        stepped = time.perf_counter()
        if probe is not None:
            probe.after_iteration(t_s, core, out, started)
        finished = time.perf_counter()
        timings["step"].append(stepped - started)
        timings["probe"].append(finished - stepped)
        timings["handling"].append(finished - started)
    if probe is not None:
        report = probe.close()
        timings["report"] = [float(report.rows_written), float(report.rows_recorded)]
    return timings


def _pacer(period_s: float) -> Callable[[int], float]:
    start = time.monotonic() + 0.2

    def wait(index: int) -> float:
        deadline = start + index * period_s
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        return time.monotonic() - deadline

    return wait


def _median_of_rounds(rounds: list[dict[str, float]]) -> dict[str, float]:
    return {key: statistics.median(values[key] for values in rounds) for key in rounds[0]}


def measure(frames: Frames, rate_hz: float, directory: Path, rounds: int,
            paced: bool) -> dict[str, dict[str, float]]:
    """Per variant, the median over ``rounds`` of each statistic (variants interleaved)."""
    period_s = 1.0 / rate_hz
    results: dict[str, list[dict[str, float]]] = {variant: [] for variant in VARIANTS}
    for round_index in range(rounds):
        order = VARIANTS[round_index % 3:] + VARIANTS[:round_index % 3]
        for variant in order:
            probe = _probe(variant, rate_hz, directory)  # returns once the logger is ready
            timings = _run_steps(frames, rate_hz, probe, _pacer(period_s) if paced else None)
            step, probe_cost, handling = (_percentiles_us(timings[key])
                                          for key in ("step", "probe", "handling"))
            values = {"step_p50": step[0], "step_p99": step[1], "probe_p50": probe_cost[0],
                      "probe_p99": probe_cost[1], "probe_max": probe_cost[2],
                      "handling_p50": handling[0], "handling_p99": handling[1],
                      "handling_max": handling[2]}
            if paced:
                late = np.asarray(timings["late"])
                jitter = _percentiles_us(list(late))
                busy = late + np.asarray(timings["handling"])
                values |= {"jitter_p50": jitter[0], "jitter_p99": jitter[1],
                           "jitter_max": jitter[2],
                           "late_half_period_percent": 100.0 * float(np.mean(late > period_s / 2)),
                           "overruns": float(np.count_nonzero(busy > period_s))}
            report = timings.get("report")
            values["rows_written"] = report[0] if report else math.nan
            values["rows_recorded"] = report[1] if report else math.nan
            results[variant].append(values)
    return {variant: _median_of_rounds(values) for variant, values in results.items()}


def cost_table(results: dict[str, dict[str, float]]) -> list[str]:
    lines = ["| telemetry | step p50 | step p99 | probe p50 | probe p99 | probe max | "
             "step+probe p50 | step+probe p99 | rows written |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for variant, values in results.items():
        rows = ("-" if variant == "off"
                else f"{values['rows_written']:.0f} of {values['rows_recorded']:.0f}")
        lines.append(f"| {variant} | {values['step_p50']:.1f} | {values['step_p99']:.1f} | "
                     f"{values['probe_p50']:.2f} | {values['probe_p99']:.2f} | "
                     f"{values['probe_max']:.0f} | {values['handling_p50']:.1f} | "
                     f"{values['handling_p99']:.1f} | {rows} |")
    return lines


def jitter_table(results: dict[str, dict[str, float]]) -> list[str]:
    lines = ["| telemetry | jitter p50 | jitter p99 | jitter max | handling p50 | "
             "handling p99 | handling max | starts > ½ period late | overruns |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for variant, values in results.items():
        lines.append(f"| {variant} | {values['jitter_p50']:.0f} | {values['jitter_p99']:.0f} | "
                     f"{values['jitter_max']:.0f} | {values['handling_p50']:.0f} | "
                     f"{values['handling_p99']:.0f} | {values['handling_max']:.0f} | "
                     f"{values['late_half_period_percent']:.2f} % | "
                     f"{values['overruns']:.0f} |")
    return lines


_LOOP = re.compile(r"(?:loop timing: handling|step time) p50 (\d+) us, p99 (\d+) us")


def demo_table(runs: int, directory: Path) -> list[str]:
    """``pneusus-hil demo`` per sink, the sinks interleaved run by run; medians of the runs."""
    variants = {"off": ["--telemetry", "off"], "file": [],
                "absent viewer": ["--telemetry", "url", "--telemetry-url",
                                  viewer_url("127.0.0.1", _free_port())]}
    p50s: dict[str, list[float]] = {variant: [] for variant in variants}
    p99s: dict[str, list[float]] = {variant: [] for variant in variants}
    for run in range(runs):
        for variant, extra in variants.items():
            out = directory / f"demo-{variant.replace(' ', '-')}-{run}"
            completed = subprocess.run(
                [sys.executable, "-m", "pneusus_hil.cli", "demo", "--duration-s", "2",
                 "--out", str(out), *extra], capture_output=True, text=True, timeout=300)
            match = _LOOP.search(completed.stdout)
            if completed.returncode != 0 or match is None:
                raise SystemExit(f"demo failed: {completed.stderr.strip()[-300:]}")
            p50s[variant].append(float(match.group(1)))
            p99s[variant].append(float(match.group(2)))
    lines = ["| telemetry | runs | daemon handling p50 (median of runs) | "
             "daemon handling p99 (median of runs) |", "|---|---:|---:|---:|"]
    for variant in variants:
        lines.append(f"| {variant} | {runs} | {statistics.median(p50s[variant]):.0f} | "
                     f"{statistics.median(p99s[variant]):.0f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--duration-s", type=float, default=5.0, help="plant time per variant")
    parser.add_argument("--rounds", type=int, default=3,
                        help="rounds per variant, variants interleaved; medians are shown")
    parser.add_argument("--demo-runs", type=int, default=3, help="demo runs per sink (0: none)")
    parser.add_argument("--fifo-priority", type=int, default=0,
                        help="run the loop SCHED_FIFO at this priority with reset-on-fork, as "
                        "deploy/pneusus-hil.service does (0: unchanged)")
    arguments = parser.parse_args()
    if arguments.fifo_priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                              os.sched_param(arguments.fifo_priority))
        print(f"loop: SCHED_FIFO {arguments.fifo_priority}, reset on fork (loggers start "
              "SCHED_OTHER and put themselves to SCHED_IDLE)")
    codec = Codec.from_dbc()
    frames = record_frames(arguments.rate_hz, arguments.duration_s, codec)
    print(f"{len(frames.times_s)} control periods at {arguments.rate_hz:g} Hz per variant, "
          f"times in µs\n")
    with tempfile.TemporaryDirectory(prefix="telemetry-bench-") as name:
        directory = Path(name)
        rate_hz, rounds = arguments.rate_hz, arguments.rounds
        print(f"Cost per control step (as fast as possible), median of {rounds} rounds:\n")
        print("\n".join(cost_table(measure(frames, rate_hz, directory, rounds, False))))
        print(f"\nLoop jitter, paced at {rate_hz:g} Hz on absolute deadlines (time.sleep), "
              f"median of {rounds} rounds:\n")
        print("\n".join(jitter_table(measure(frames, rate_hz, directory, rounds, True))))
        if arguments.demo_runs > 0:
            print("\npneusus-hil demo --duration-s 2 (lock-step, 500 Hz, processes):\n")
            print("\n".join(demo_table(arguments.demo_runs, directory)))


if __name__ == "__main__":
    main()
