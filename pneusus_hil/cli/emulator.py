"""Command line of the plant emulator process, ``pneusus-emulator``.

The emulator's composition root: it wires the plant emulator (:mod:`plant_emulator`, which
knows only the plant, the CAN layer and the configuration helpers) to the scenario files, the
KPIs and the telemetry. ``python -m pneusus_hil.cli.emulator`` runs it too.

Example (lock-step, paper scenario, 10 s at 500 Hz on the loopback broker)::

    pneusus-emulator --scenario paper --rate-hz 500 --duration-s 10 --timing lockstep \\
        --interface loopback --out out/hil

Bad input prints one line naming the option, its value and what is allowed, and exits 2. Before
the bus is opened the run length (at least a few control periods), its memory
(:mod:`pneusus_hil.sim.memory`) and ``--out`` (created, a probe file written) are checked; the
results are written all or none through a staging directory, so a failure while writing them
(a full disk) is one line, exit code 2, and leaves none of them.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn, TypeVar

import can

from plant_emulator.core import EmulatorCore, SensorNoise
from plant_emulator.frame_security import EmulatorFrameSecurity, open_emulator_streams
from plant_emulator.service import ServiceSettings, run_emulator, write_results
from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec
from pneusus_hil.can.transport import (
    DEFAULT_PORTS,
    INTERFACES,
    ConnectInterruptedError,
    TransportConfig,
    open_bus_within,
)
from pneusus_hil.cli.options import (
    SCENARIO_HELP,
    HelpFormatter,
    add_timing_option,
    add_version_option,
    check_output_directory,
    check_run_length,
    choices_epilog,
    choices_section,
    parse_duration_s,
    parse_rate_hz,
    parse_timing,
    scenarios_section,
    sinks_section,
    timing_section,
)
from pneusus_hil.errors import ConfigError, PneususError
from pneusus_hil.files import final_paths, staged_directory, writing_outputs
from pneusus_hil.runtime import freeze_start_objects
from pneusus_hil.sim.comparison import plant_kpis
from pneusus_hil.sim.memory import check_memory, estimate_memory, run_rows
from pneusus_hil.sim.scenario import resolve_scenario, with_plant_model
from pneusus_hil.telemetry.options import add_telemetry_options, telemetry_from_options
from pneusus_hil.telemetry.probes import EmulatorProbe

T = TypeVar("T")

PROG = "pneusus-emulator"
CONNECT_TIMEOUT_S = 5.0
"""Longest wait for the bus (or the loopback broker) to answer at start, in s."""
_EXTRA_COLUMNS = 13
"""Columns of the emulator's run besides the plant's: its command ages (1) and the table it
builds to write the series CSV (12)."""


_INTERFACE_NOTES = {
    "socketcan": "a Linux CAN interface (can0 on the bench, vcan0 for software only)",
    "udp_multicast": "python-can's UDP multicast bus between processes (tests use a private "
    "network namespace)",
    "loopback": "the python-can-remote broker on 127.0.0.1 (python -m pneusus_hil.can.loopback; "
    "no root)",
    "virtual": "python-can's in-process bus (one process only)",
}
"""One sentence per transport of :data:`INTERFACES`."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block), exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{PROG}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The ``pneusus-emulator`` argument parser (values are validated after parsing)."""
    parser = _Parser(
        prog=PROG, formatter_class=HelpFormatter,
        description="The plant side of the HIL loop: the pneumatic quarter car of the scenario "
        "(road, load, faults) on a CAN bus. Each period it sends the corner's sensor frame "
        "(two heights, the bellow pressure) and applies the valve command that answers it; at "
        "the end it writes the true-state series, the KPIs and the run's facts to --out "
        "(emulator_series.csv, emulator_kpis.json, emulator_run.json; `pneusus-hil report "
        "OUT` draws the figures). Run the controller with `pneusus-hil run` on the same bus, "
        "or both at once with `pneusus-hil demo`.",
        epilog=choices_epilog(scenarios_section(), timing_section(),
                              choices_section("interfaces (--interface)", _INTERFACE_NOTES),
                              sinks_section()),
    )
    add_version_option(parser)
    add = parser.add_argument
    add("--scenario", default="paper", help=SCENARIO_HELP)
    add("--plant", default=None,
        help="plant model, paper or physical: the scenario on that plant with its default "
        "parameters (default: the scenario's plant.model)")
    add("--rate-hz", default="500", help="control / sensor rate in Hz (default: 500)")
    add("--duration-s", default=None, help="simulated time in s (default: the scenario's)")
    add_timing_option(parser, "lockstep", deprecated={"--mode": None})
    add("--interface", default="loopback",
        help=f"CAN transport: {', '.join(INTERFACES)}, see below (default: loopback)")
    add("--channel", default=None, help="bus channel (default: the interface's)")
    add("--port", default=None,
        help="udp_multicast UDP port / loopback broker TCP port (default: "
        + ", ".join(f"{port} for {name}" for name, port in DEFAULT_PORTS.items()) + ")")
    add("--dbc", default=str(DEFAULT_DBC_PATH), help="CAN matrix (default: dbc/pneusus.dbc)")
    add("--out", default=None, help="output directory (default: out/emulator-SCENARIO)")
    add("--noise-m", default="0", help="std of white noise on both heights in m (default: 0)")
    add("--noise-pa", default="0", help="std of white noise on the pressure in Pa (default: 0)")
    add("--seed", default="1", help="seed of the sensor noise (default: 1)")
    add("--command-timeout-s", default="1",
        help="lock-step: longest wait for each command in s (default: 1)")
    add("--preroll-timeout-s", default="10",
        help="longest wait for an ACTIVE daemon at t = 0 in s, 0 = none (default: 10)")
    add("--key", default=None,
        help="AES-128 key file shared with the daemon: sign the sensor frames and accept only "
        "authenticated valve commands, the daemon's [security] authenticate_* options "
        "(default: no authenticated streams)")
    add("--command-freshness", default=None,
        help="with --key: file that keeps the command stream's freshness lease across "
        "restarts (default: kept in memory only)")
    add("--peer-timeout-s", default="3",
        help="end the run when no valid command came for this long (wall-clock s; "
        "0 = wait forever) (default: 3)")
    add_telemetry_options(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pneusus-emulator``; returns the exit code."""
    arguments = build_parser().parse_args(argv)
    try:
        return _run(arguments)
    except PneususError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except (can.CanError, OSError) as error:
        print(f"{PROG}: error: bus failed during the run: {' '.join(str(error).split())}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


def _run(arguments: argparse.Namespace) -> int:
    scenario = _as_option("scenario", lambda: resolve_scenario(arguments.scenario))
    if arguments.plant is not None:
        scenario = with_plant_model(scenario, arguments.plant, "--plant")
    rate_hz = parse_rate_hz(arguments.rate_hz)
    duration_s = parse_duration_s(arguments.duration_s)
    mode = parse_timing(arguments.timing)
    interface = _choice("--interface", arguments.interface, INTERFACES)
    noise = SensorNoise(
        height_std_m=_number("--noise-m", arguments.noise_m, 0.0, 0.01),
        pressure_std_pa=_number("--noise-pa", arguments.noise_pa, 0.0, 1e4),
        seed=int(_number("--seed", arguments.seed, 0, 2**32 - 1, integer=True)),
    )
    settings = ServiceSettings(
        mode=mode,
        command_timeout_s=_number("--command-timeout-s", arguments.command_timeout_s, 1e-3, 60.0),
        preroll_timeout_s=_number("--preroll-timeout-s", arguments.preroll_timeout_s, 0.0, 3600),
        peer_timeout_s=_number("--peer-timeout-s", arguments.peer_timeout_s, 0.0, 3600),
    )
    port = None
    if arguments.port is not None:
        port = int(_number("--port", arguments.port, 1, 65535, integer=True))
    try:
        transport = TransportConfig(interface=interface, channel=arguments.channel, port=port)
    except ConfigError as error:
        raise ConfigError(f"--{error.field.removeprefix('can.')}", error.value,
                          error.allowed) from None
    codec = _as_option("dbc", lambda: Codec.from_dbc(arguments.dbc))
    length_s = check_run_length(duration_s, scenario, rate_hz)
    check_memory(estimate_memory(run_rows(length_s, rate_hz), [_EXTRA_COLUMNS]),
                 f"the emulator run ({length_s:g} s at {rate_hz:g} Hz)")
    sender, command_verifier = _frame_streams(arguments, codec)
    core = EmulatorCore(scenario, 1.0 / rate_hz, codec, noise, duration_s,
                        sensor_sender=sender, command_verifier=command_verifier)
    if mode == "lockstep" and core.faults is not None and core.faults.has_bus_faults:
        raise ConfigError("--timing", mode, "the scenario's bus faults (drop, delay, CRC, "
                          "counter, length, Data ID, babbling) need --timing realtime")
    out_dir = check_output_directory("--out", arguments.out or f"out/emulator-{scenario.name}")
    sink, recording_id, send_blueprint = telemetry_from_options(arguments)
    stop = threading.Event()
    restore = _stop_on_signals(stop)
    try:
        bus = open_bus_within(transport, CONNECT_TIMEOUT_S, stop.is_set)
    except ConnectInterruptedError:
        restore()
        print(f"{PROG}: interrupted while connecting to {transport.description}",
              file=sys.stderr)
        return 130
    except BaseException:
        restore()
        raise
    probe = EmulatorProbe.open(sink, recording_id, send_blueprint, rate_hz)
    try:
        faults = f", {len(scenario.faults)} scheduled faults" if scenario.faults else ""
        print(f"{PROG}: {scenario.name}, {rate_hz:g} Hz, {core.duration_s:g} s, {mode} on "
              f"{transport.description}{faults}", file=sys.stderr, flush=True)
        freeze_start_objects()  # no 100 ms full collection inside the loop
        report = run_emulator(core, bus, settings, stop=stop, probe=probe)
    finally:
        restore()
        bus.shutdown()
        if probe is not None:
            print(f"{PROG}: {probe.close().line()}", file=sys.stderr)
    if settings.preroll_timeout_s > 0 and not report.engaged:
        print(f"{PROG}: warning: no ACTIVE command within {settings.preroll_timeout_s:g} s "
              "of pre-roll; the run started anyway", file=sys.stderr)
    kpis = plant_kpis(core.series(), scenario, core.divergence_time_s)
    with writing_outputs("--out", out_dir), staged_directory(out_dir) as staging:
        paths = write_results(core, report, staging, kpis)
    paths = final_paths(paths, staging, out_dir)
    print(f"{PROG}: {report.periods} periods in {report.wall_time_s:.2f} s, "
          f"{report.applied_commands} commands applied, {report.missed_periods} periods "
          f"without a command, {report.late_periods} late", file=sys.stderr)
    if report.divergence_time_s is not None:
        print(f"{PROG}: the plant diverged at {report.divergence_time_s:.4f} s "
              f"({report.divergence_reason})", file=sys.stderr)
    for path in paths:
        print(path)
    if report.peer_fingerprint is not None:
        print(f"{PROG}: error: the controller runs a DBC with another wire layout (fingerprint "
              f"0x{report.peer_fingerprint:08X}, ours 0x{codec.fingerprint:08X}): it would "
              "decode our frames otherwise; the run ended", file=sys.stderr)
        return 2
    if report.peer_lost:
        print(f"{PROG}: error: no valid command from the controller for "
              f"{settings.peer_timeout_s:g} s (plant time {core.t_s:.3f} s): the controller is "
              f"gone; the run ended early, the results cover {report.periods} periods",
              file=sys.stderr)
        return 1
    if report.stopped_early:
        print(f"{PROG}: interrupted after {report.periods} periods", file=sys.stderr)
        return 130
    return 0


def _frame_streams(arguments: argparse.Namespace, codec: Codec) -> tuple:
    """The sensor sender and command verifier of ``--key`` (both ``None`` without a key)."""
    if arguments.key is None:
        if arguments.command_freshness is not None:
            raise ConfigError("--command-freshness", arguments.command_freshness,
                              "needs --key")
        return None, None
    from pneusus_hil.daemon.authentication import load_key

    try:
        key = load_key(Path(arguments.key))
    except ConfigError as error:
        raise ConfigError("--key", error.value, error.allowed) from None
    freshness = Path(arguments.command_freshness) if arguments.command_freshness else None
    return open_emulator_streams(EmulatorFrameSecurity(key=key, freshness_path=freshness),
                                 codec)


def _stop_on_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT/SIGTERM set ``stop`` (the run ends and writes its results); returns a restorer."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}

    def handler(number: int, frame: object) -> None:
        stop.set()

    for number in previous:
        signal.signal(number, handler)

    def restore() -> None:
        for number, action in previous.items():
            signal.signal(number, action)

    return restore


def _as_option(field: str, build: Callable[[], T]) -> T:
    """Call ``build``; a ConfigError about ``field`` itself names the option ``--field``."""
    try:
        return build()
    except ConfigError as error:
        if error.field != field or error.source is not None:
            raise
        raise ConfigError(f"--{field}", error.value, error.allowed) from None


def _choice(option: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ConfigError(option, value, f"allowed: {', '.join(allowed)}")
    return value


def _number(option: str, text: str, low: float, high: float, integer: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(option, text, "must be a number") from None
    if not math.isfinite(value) or not low <= value <= high:
        raise ConfigError(option, text, f"allowed: {low:g} to {high:g}")
    if integer and not value.is_integer():
        raise ConfigError(option, text, "must be an integer")
    return value


if __name__ == "__main__":
    sys.exit(main())
