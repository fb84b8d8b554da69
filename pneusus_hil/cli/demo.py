"""``pneusus-hil demo``: the embedded default. Broker, emulator and daemon as separate processes.

Starts the loopback CAN broker (127.0.0.1 only, no root), the plant emulator and the controller
daemon as two further processes, runs the paper scenario (lock-step by default,
``--timing realtime`` for wall-clock pacing), then prints the KPI table of the true plant
states and where the candump log and the results are. Telemetry (``--telemetry``, default
``file``): both processes log into one Rerun recording (same recording id, the daemon sends
the blueprint), saved as ``OUT/telemetry.rrd``; the demo prints how to open it.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pneusus_hil.can.loopback import LoopbackBroker
from pneusus_hil.cli.options import (
    SCENARIO_HELP,
    add_timing_option,
    check_output_directory,
    choices_epilog,
    controllers_section,
    parse_duration_s,
    parse_rate_hz,
    parse_timing,
    scenarios_section,
    sinks_section,
    timing_section,
)
from pneusus_hil.errors import ConfigError, PneususError
from pneusus_hil.sim.comparison import format_value
from pneusus_hil.telemetry.demo_wiring import DemoTelemetry

_SHUTDOWN_TIMEOUT_S = 3.0
_DAEMON_STOP_TIMEOUT_S = 20.0
"""After a finished run the daemon closes its telemetry (the logger's close waits up to 15 s, and
the logger runs SCHED_IDLE, so on a busy machine it can take seconds) before SIGKILL."""
_WATCH_INTERVAL_S = 0.05


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` parser."""
    parser = subparsers.add_parser(
        "demo", help="closed loop over a loopback CAN bus: emulator and daemon as processes",
        description="The whole HIL loop on this machine, no root and no CAN hardware: a "
        "loopback CAN broker on 127.0.0.1, the plant emulator (pneusus-emulator) and the "
        "controller daemon (pneusus-hil run) as separate processes exchanging real CAN frames. "
        "It prints the KPIs of the true plant states by group, the daemon's summary, and where "
        "the candump log, the results and the Rerun recording are; `pneusus-hil report OUT` "
        "then draws the paper's figures and `pneusus-hil replay OUT/bus.log` replays the log.",
        epilog=choices_epilog(controllers_section(), scenarios_section(), timing_section(),
                              sinks_section()),
    )
    parser.add_argument("--scenario", default="paper", help=SCENARIO_HELP)
    parser.add_argument("--controller", default="proposed",
                        help="controller, see the list below (default: proposed)")
    parser.add_argument("--rate-hz", default="500",
                        help="control rate in Hz: 200, 500 or 1000 (default: 500)")
    parser.add_argument("--duration-s", default=None,
                        help="simulated time in s (default: the scenario's)")
    add_timing_option(parser, "lockstep", deprecated={"--realtime": "realtime"})
    parser.add_argument("--out", default="out/demo", help="output directory (default: out/demo)")
    parser.add_argument("--telemetry", default="file",
                        help="Rerun telemetry sink: off, file (OUT/telemetry.rrd), url or spawn, "
                        "see below (default: file)")
    parser.add_argument("--telemetry-url", default=None,
                        help="--telemetry url: a running viewer, rerun+http://HOST:PORT/proxy "
                        "(default: none)")
    parser.add_argument("--telemetry-memory-limit", default="1GB",
                        help="--telemetry spawn: memory limit of the viewer (default: 1GB)")
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Run the demo; returns the exit code."""
    from pneusus_hil.control.registry import CONTROLLER_NAMES

    realtime = parse_timing(arguments.timing) == "realtime"
    rate_hz = parse_rate_hz(arguments.rate_hz)
    if rate_hz not in (200.0, 500.0, 1000.0):
        raise ConfigError("--rate-hz", arguments.rate_hz, "allowed: 200, 500, 1000")
    duration_s = parse_duration_s(arguments.duration_s)
    if arguments.controller not in CONTROLLER_NAMES:
        raise ConfigError(
            "--controller", arguments.controller, f"allowed: {', '.join(CONTROLLER_NAMES)}"
        )
    out_dir = check_output_directory("--out", arguments.out).resolve()
    log_path = out_dir / "bus.log"
    telemetry = DemoTelemetry.prepare(arguments.telemetry, out_dir, arguments.telemetry_url,
                                      arguments.telemetry_memory_limit)
    if telemetry.notice:
        print(f"demo: {telemetry.notice}", file=sys.stderr)
    started = time.perf_counter()
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        config_path = out_dir / "daemon.toml"
        config_path.write_text(
            '[bus]\ninterface = "loopback"\nchannel = "127.0.0.1"\n'
            f'port = {broker.port}\n\n[daemon]\ncontroller = "{arguments.controller}"\n'
            f"rate_hz = {int(rate_hz)}\nauto_engage = true\n\n"
            f'[log]\ncandump = "{log_path}"\n' + telemetry.daemon_table()
        )
        emulator_command = [
            sys.executable, "-m", "pneusus_hil.cli.emulator",
            "--scenario", arguments.scenario, "--rate-hz", str(rate_hz),
            "--timing", "realtime" if realtime else "lockstep",
            "--interface", "loopback", "--channel", "127.0.0.1", "--port", str(broker.port),
            "--out", str(out_dir / "emulator"),
        ]  # fmt: skip
        if duration_s is not None:
            emulator_command += ["--duration-s", str(duration_s)]
        emulator_command += telemetry.emulator_arguments()
        daemon_command = [
            sys.executable, "-m", "pneusus_hil.cli", "run", "--config", str(config_path),
            "--timing", "realtime" if realtime else "lockstep", *telemetry.daemon_arguments(),
        ]
        daemon, emulator = _run_pair(daemon_command, emulator_command, out_dir)
    if daemon.failed_first:
        print(f"pneusus-hil: error: the daemon stopped during the run (exit code "
              f"{daemon.returncode}): {daemon.last_error_line()}; the emulator was stopped",
              file=sys.stderr)
        return 1
    if emulator.returncode != 0:
        raise PneususError(f"the emulator failed (exit code {emulator.returncode}): "
                           f"{emulator.last_error_line()}")
    if daemon.returncode != 0:
        raise PneususError(f"the daemon failed (exit code {daemon.returncode}): "
                           f"{daemon.last_error_line()}")
    telemetry_lines = telemetry.finish()
    sys.stderr.write(telemetry.mention_parts(emulator.stderr))
    kpis = json.loads((out_dir / "emulator" / "emulator_kpis.json").read_text())
    print(
        f"demo: {arguments.controller} on {arguments.scenario}, {rate_hz:g} Hz, "
        f"{'real time' if realtime else 'lock-step'}, over a loopback CAN bus; KPIs of the "
        "true plant states:"
    )
    for line in kpi_lines(kpis):
        print(line)
    print(f"\n{telemetry.mention_parts(daemon.stdout).strip()}")
    for line in where_lines(out_dir, log_path) + telemetry_lines:
        print(line)
    print(f"figures:     pneusus-hil report {out_dir} (the paper's Figs. 3-9 of this run, "
          "--format png|svg|pdf)")
    print(f"replay:      pneusus-hil replay {log_path} (the log through a fresh controller)")
    print(f"wall time {time.perf_counter() - started:.2f} s")
    return 0


KPI_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("comfort", "RMS body acceleration weighted for how people feel it (ISO 2631-1 Wk; the "
     "paper's W(s)): lower is better",
     ("rms_acceleration_iso_wk_m_s2", "rms_acceleration_paper_w_m_s2")),
    ("tracking", "how far the body moves and whether e1 = x1 - x_d stays in the prescribed "
     "funnel (violations 0, margin > 0) and settles within rho_inf",
     ("rms_body_displacement_m", "peak_body_displacement_m", "ppf_violation_samples",
      "funnel_replans", "ppf_min_margin_m", "settling_time_s")),
    ("suspension", "rattle space and road holding: |RSD| <= 1 keeps the bellow within its "
     "travel, |RTF| < 1 keeps the wheel on the road",
     ("max_abs_rsd", "max_abs_rsd_after_skip", "max_abs_rtf")),
    ("valve", "effort: RMS command, its total variation (chattering) and the share of the "
     "time at the limit u_B",
     ("rms_valve_voltage_v", "total_variation_valve_voltage_v", "saturated_fraction")),
    ("run", "when the plant diverged (- if it did not) and the span analysed",
     ("divergence_time_s", "duration_s")),
)
"""The demo's KPI table: groups, one line of explanation each, their KPIs in order."""


def kpi_lines(kpis: dict[str, float | None]) -> list[str]:
    """The KPI table by group, each group headed by its one-line explanation; KPIs no group
    names come last under "other"."""
    grouped = [key for _, _, keys in KPI_GROUPS for key in keys]
    others = tuple(key for key in kpis if key not in grouped)
    groups = [*KPI_GROUPS, *([("other", "", others)] if others else [])]
    width = max(len(key) for key in kpis)
    lines: list[str] = []
    for name, explanation, keys in groups:
        present = [key for key in keys if key in kpis]
        if not present:
            continue
        lines.append(f"\n{name}: {explanation}" if explanation else f"\n{name}:")
        for key in present:
            value = kpis[key]
            lines.append(f"  {key:<{width}}  {format_value(math.nan if value is None else value)}")
    return lines


def where_lines(out_dir: Path, log_path: Path) -> list[str]:
    """Where the candump log and the emulator's results are: only files that exist."""
    lines = []
    if log_path.is_file():
        lines.append(f"candump log: {log_path}")
    results = out_dir / "emulator"
    names = [name for name in ("emulator_kpis.json", "emulator_series.csv", "emulator_run.json")
             if (results / name).is_file()]
    if names:
        lines.append(f"results:     {results}/ ({', '.join(names)})")
    return lines


@dataclass
class _Finished:
    """A child process of the demo after the run: exit code and what it printed."""

    returncode: int
    stdout: str
    stderr: str
    failed_first: bool = False
    """It ended before the other process of the pair (the run could not go on)."""

    def last_error_line(self) -> str:
        lines = [line for line in self.stderr.strip().splitlines() if line.strip()]
        return lines[-1] if lines else "(no message)"


def _run_pair(daemon_command: list[str], emulator_command: list[str],
              out_dir: Path) -> tuple[_Finished, _Finished]:
    """Start the daemon, then the emulator; watch both until the emulator is done.

    A daemon that ends first ends the emulator within ``_SHUTDOWN_TIMEOUT_S`` (the run cannot go
    on without it); otherwise the daemon is asked to stop (SIGTERM) when the emulator is done.
    Output goes to files in ``out_dir`` (a pipe nobody reads could fill and stall a child).
    """
    files = {name: open(out_dir / f"{name}.txt", "w+")  # noqa: SIM115 - closed below
             for name in ("daemon-stdout", "daemon-stderr", "emulator-stdout",
                          "emulator-stderr")}
    try:
        daemon = subprocess.Popen(daemon_command, stdout=files["daemon-stdout"],
                                  stderr=files["daemon-stderr"], text=True)
        print(f"demo: daemon pid {daemon.pid}", file=sys.stderr)
        emulator = subprocess.Popen(emulator_command, stdout=files["emulator-stdout"],
                                    stderr=files["emulator-stderr"], text=True)
        daemon_first = False
        while emulator.poll() is None:
            if daemon.poll() is not None:
                daemon_first = True
                _stop(emulator)
                break
            time.sleep(_WATCH_INTERVAL_S)
        _stop(daemon, _SHUTDOWN_TIMEOUT_S if daemon_first else _DAEMON_STOP_TIMEOUT_S)
        outputs = {}
        for name, handle in files.items():
            handle.seek(0)
            outputs[name] = handle.read()
    finally:
        for name, handle in files.items():
            handle.close()
            (out_dir / f"{name}.txt").unlink(missing_ok=True)
    return (_Finished(daemon.returncode, outputs["daemon-stdout"], outputs["daemon-stderr"],
                      failed_first=daemon_first),
            _Finished(emulator.returncode, outputs["emulator-stdout"],
                      outputs["emulator-stderr"]))


def _stop(process: subprocess.Popen[str], timeout_s: float = _SHUTDOWN_TIMEOUT_S) -> None:
    """SIGTERM, then SIGKILL after ``timeout_s``."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
