"""Soak benchmark: resident memory of the daemon and the emulator over a long run.

Starts the loopback CAN broker (127.0.0.1 only), the controller daemon and the plant emulator as
separate processes (as ``pneusus-hil demo`` does) and samples both processes' resident set size
(``VmRSS`` of ``/proc/PID/status``) every ``--sample-s`` seconds of wall time until the emulator
has run its scenario. Lock-step (default) runs as fast as the processes allow; ``--timing
realtime`` paces the emulator on the wall clock. Prints the samples, the growth after the first
minute, and writes JSON (``--out``). A measurement, not a test.

    .venv/bin/python benchmarks/memory_soak.py --duration-s 600 --rate-hz 500
    .venv/bin/python benchmarks/memory_soak.py --timing realtime --duration-s 3600
    .venv/bin/python benchmarks/memory_soak.py --timing realtime --duration-s 3600 \
        --controller proposed_road --plant physical --daemon 'bridge_limit_periods = 6'

``--plant physical`` runs the emulator on the physical corner and gives the daemon the corner's
``[static_pressure]`` table (as the lock-step HIL test does); ``--daemon`` adds lines to the
daemon's ``[daemon]`` table. The report includes the emulator's run facts (late periods, a
divergence and when).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pneusus_hil.can.loopback import LoopbackBroker
from pneusus_hil.sim.scenario import (
    daemon_static_pressure_table,
    paper_scenario,
    with_plant_model,
)


def resident_kib(pid: int) -> int | None:
    """Resident set size of process ``pid`` in KiB (``None`` once it has ended)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def _emulator_run(work: Path) -> dict:
    """The emulator's run facts (``emulator_run.json``), empty when it wrote none."""
    path = work / "emulator" / "emulator_run.json"
    if not path.is_file():
        return {}
    run = json.loads(path.read_text())
    return {key: run.get(key) for key in ("periods", "late_periods", "lateness_p99_s",
                                          "lateness_max_s", "divergence_time_s",
                                          "divergence_reason", "missed_periods")}


def growth_after_kib(samples: list[tuple[float, int]], after_s: float) -> float:
    """Largest RSS after ``after_s`` minus the RSS at ``after_s`` (KiB); NaN if too short."""
    later = [kib for t_s, kib in samples if t_s >= after_s]
    if len(later) < 2:
        return float("nan")
    return float(max(later) - later[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration-s", type=float, default=600.0, help="simulated time (s)")
    parser.add_argument("--rate-hz", type=int, default=500, choices=(200, 500, 1000))
    parser.add_argument("--timing", default="lockstep", choices=("lockstep", "realtime"))
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--sample-s", type=float, default=10.0, help="wall time between samples")
    parser.add_argument("--plant", default="paper", choices=("paper", "physical"))
    parser.add_argument("--daemon", default="", help="extra lines of the daemon's [daemon] table")
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks/memory_soak.json"))
    arguments = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="pneusus-soak-"))
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        config = work / "daemon.toml"
        config.write_text(f'[bus]\ninterface = "loopback"\nport = {broker.port}\n'
                          f'[daemon]\ncontroller = "{arguments.controller}"\n'
                          f"rate_hz = {arguments.rate_hz}\nauto_engage = true\n"
                          f"{arguments.daemon}\n" + daemon_static_pressure_table(
                              with_plant_model(paper_scenario(), arguments.plant)))
        daemon = subprocess.Popen(
            [sys.executable, "-m", "pneusus_hil.cli", "run", "--config", str(config),
             "--timing", arguments.timing],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        emulator = subprocess.Popen(
            [sys.executable, "-m", "pneusus_hil.cli.emulator", "--scenario", "paper",
             "--rate-hz", str(arguments.rate_hz), "--duration-s", str(arguments.duration_s),
             "--timing", arguments.timing, "--interface", "loopback", "--port", str(broker.port),
             "--plant", arguments.plant,
             "--out", str(work / "emulator")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started = time.monotonic()
        samples: dict[str, list[tuple[float, int]]] = {"daemon": [], "emulator": []}
        while emulator.poll() is None:
            elapsed_s = time.monotonic() - started
            for name, process in (("daemon", daemon), ("emulator", emulator)):
                kib = resident_kib(process.pid)
                if kib is not None:
                    samples[name].append((elapsed_s, kib))
            print(f"{elapsed_s:7.0f} s  daemon {samples['daemon'][-1][1] / 1024:7.1f} MiB  "
                  f"emulator {samples['emulator'][-1][1] / 1024:7.1f} MiB", flush=True)
            with contextlib.suppress(subprocess.TimeoutExpired):
                emulator.wait(timeout=arguments.sample_s)
        daemon.terminate()
        daemon_out, daemon_err = daemon.communicate(timeout=30)
    wall_s = time.monotonic() - started
    report = {
        "timing": arguments.timing, "rate_hz": arguments.rate_hz,
        "simulated_s": arguments.duration_s, "wall_s": wall_s,
        "emulator_exit_code": emulator.returncode, "daemon_exit_code": daemon.returncode,
        "plant": arguments.plant, "controller": arguments.controller,
        "daemon_lines": arguments.daemon,
        "daemon_summary": daemon_out.strip().splitlines(),
        "emulator_run": _emulator_run(work),
        "growth_after_first_minute_kib": {
            name: growth_after_kib(values, 60.0) for name, values in samples.items()},
        "samples": samples,
    }
    arguments.out.parent.mkdir(parents=True, exist_ok=True)
    arguments.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\n{arguments.timing}, {arguments.rate_hz} Hz, {arguments.duration_s:g} s simulated "
          f"in {wall_s:.0f} s wall; emulator exit {emulator.returncode}")
    for name, values in samples.items():
        first, last = values[0][1], values[-1][1]
        print(f"{name:9s} RSS first {first / 1024:.1f} MiB, last {last / 1024:.1f} MiB, growth "
              f"after the first minute {report['growth_after_first_minute_kib'][name] / 1024:.2f}"
              " MiB")
    print(f"emulator: {report['emulator_run']}")
    for line in report["daemon_summary"]:
        print(f"daemon: {line}")
    if daemon_err.strip():
        print(f"daemon stderr: {daemon_err.strip().splitlines()[-1]}")
    print(f"written {arguments.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
