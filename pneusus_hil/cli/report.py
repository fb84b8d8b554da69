"""``pneusus-hil report RUN``: the paper's figures and the KPI table of a recorded run.

``RUN`` is a demo output directory (with ``emulator/`` inside) or an emulator output directory
(``emulator_series.csv``, ``emulator_kpis.json``, ``emulator_run.json``). The figures are drawn
from the emulator's true-state series; the tracking error is x1 - x_d of the scenario. When
the run has a Rerun recording (``telemetry.rrd``) the daemon's Nussbaum ζ and N(ζ) are taken
from it on the plant time line, so Fig. 9 is drawn too. Writes ``kpis.md`` and the figures
(``--format png|svg|pdf``) to
``--out`` (default ``RUN/report``) and prints the KPI table. ``--out`` is checked before
anything is read; the files are written all or none (a staging directory), so a failure (a full
disk) is one line, exit code 2, and leaves none of them.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from pneusus_hil.cli.options import (
    add_format_option,
    check_output_directory,
    choices_epilog,
    formats_section,
    parse_format,
)
from pneusus_hil.errors import ConfigError
from pneusus_hil.files import final_paths, staged_directory, writing_outputs

SERIES_FILE = "emulator_series.csv"
KPI_FILE = "emulator_kpis.json"
RUN_FILE = "emulator_run.json"
RECORDING_FILE = "telemetry.rrd"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``report`` parser."""
    parser = subparsers.add_parser(
        "report",
        help="the paper's figures and the KPI table of a recorded run (demo or emulator output)",
        description="Draw the paper's Figs. 3-9 of a recorded HIL run from the emulator's "
        "true-state series (Fig. 9, the Nussbaum signals, from the run's Rerun recording when "
        "it has one) and write the KPI table as kpis.md. RUN is a demo output directory "
        "(pneusus-hil demo --out) or an emulator output directory (pneusus-emulator --out).",
        epilog=choices_epilog(formats_section()),
    )
    parser.add_argument("run", help="the run's directory (pneusus-hil demo --out, or the "
                        "emulator's --out)")
    parser.add_argument("--out", default=None, help="where to write (default: RUN/report)")
    add_format_option(parser)
    parser.set_defaults(func=run)


def run(arguments: argparse.Namespace) -> int:
    """Write the report and print the KPI table."""
    figure_format = parse_format(arguments.format)
    run_dir = Path(arguments.run)
    find_results(run_dir)
    out_dir = check_output_directory("--out", arguments.out or run_dir / "report")
    with writing_outputs("--out", out_dir):
        table, written = write_report(run_dir, out_dir, figure_format)
    print(table)
    print(f"\nwrote {len(written)} files to {out_dir}/ (kpis.md, figures)")
    return 0


def find_results(run_dir: Path) -> Path:
    """The directory holding the emulator's results inside ``run_dir``."""
    for candidate in (run_dir, run_dir / "emulator"):
        if (candidate / SERIES_FILE).is_file() and (candidate / KPI_FILE).is_file():
            return candidate
    raise ConfigError("RUN", str(run_dir),
                      f"a directory with {SERIES_FILE} and {KPI_FILE} (or emulator/ with them)")


def write_report(run_dir: Path, out_dir: Path,
                 figure_format: str = "png") -> tuple[str, list[Path]]:
    """The KPI table (Markdown) and the files written (kpis.md first, then the figures in
    ``figure_format``), all or none (a staging directory inside ``out_dir``)."""
    from pneusus_hil.analysis.figures import write_figures
    from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
    from pneusus_hil.sim.comparison import TABLE_KPIS, markdown_table

    results = find_results(run_dir)
    series = _read_series(results / SERIES_FILE)
    kpis = {key: (math.nan if value is None else float(value))
            for key, value in json.loads((results / KPI_FILE).read_text()).items()}
    name = _controller_name(run_dir)
    scenario_name, settings, desired_m = _scenario(results / RUN_FILE)
    series["tracking_error_m"] = series["body_height_m"] - desired_m
    recording = run_dir / RECORDING_FILE
    if recording.is_file():
        series.update(_nussbaum_series(recording, series["time_s"]))
    table = markdown_table({name: kpis})
    legend = "\n".join(f"- `{key}`: {KPI_DESCRIPTIONS[key]}" for key in TABLE_KPIS
                       if key in KPI_DESCRIPTIONS)
    with staged_directory(out_dir) as staging:
        markdown = staging / "kpis.md"
        markdown.write_text(f"KPIs of the recorded run {run_dir} (scenario `{scenario_name}`, "
                            f"true plant states)\n\n{table}\n\n{legend}\n")
        figures = write_figures({name: series}, settings, staging, figure_format=figure_format)
    return table, final_paths([markdown, *figures], staging, out_dir)


def _read_series(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().split("\n", 1)[0].strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] != len(header):
        raise ConfigError(str(path), f"{data.shape[1]} columns", f"{len(header)} as in its header")
    return {name: data[:, index] for index, name in enumerate(header)}


def _controller_name(run_dir: Path) -> str:
    """The controller of the daemon configuration beside the run, else "hil"."""
    config = run_dir / "daemon.toml"
    if config.is_file():
        from pneusus_hil.daemon.config import load_daemon_config

        try:
            return load_daemon_config(config).daemon.controller
        except ConfigError:
            return "hil"
    return "hil"


def _scenario(run_file: Path) -> tuple[str, object, float]:
    """Scenario name, KPI settings and x_d (m) of the run (built-in scenarios; else defaults)."""
    from pneusus_hil.analysis.kpi import KpiSettings
    from pneusus_hil.sim.comparison import kpi_settings_for
    from pneusus_hil.sim.scenario import resolve_scenario

    name = "unknown"
    if run_file.is_file():
        name = str(json.loads(run_file.read_text()).get("scenario", "unknown"))
    try:
        scenario = resolve_scenario(name)
    except (ConfigError, OSError):
        return name, KpiSettings(), 0.0
    return name, kpi_settings_for(scenario), scenario.controller.desired_height_m


def _nussbaum_series(recording: Path, time_s: np.ndarray) -> dict[str, np.ndarray]:
    """ζ and N(ζ) of the daemon at the series' plant times (NaN where the daemon has none)."""
    from pneusus_hil.telemetry.layout import PLANT_TIMELINE
    from pneusus_hil.telemetry.readback import read_scalars

    try:
        entity = read_scalars(recording).get("/nussbaum/daemon")
    except (OSError, ValueError):
        return {}
    if entity is None:
        return {}
    times_ns, values = entity.on(PLANT_TIMELINE)
    if len(times_ns) == 0:
        return {}
    # A run of identical rows is recorded as its first and last row: the value at a period is
    # the last recorded row's at or before it (NaN before the daemon's first row, after its last).
    wanted_ns = np.rint(time_s * 1e9).astype(np.int64)
    positions = np.searchsorted(times_ns, wanted_ns, side="right") - 1
    found = (positions >= 0) & (wanted_ns <= times_ns[-1])
    positions = np.clip(positions, 0, len(times_ns) - 1)
    zeta = np.where(found, values[positions, 0], np.nan)
    gain = np.where(found, values[positions, 1], np.nan)
    if not np.any(np.isfinite(zeta)):
        return {}
    return {"nussbaum_zeta": zeta, "nussbaum_gain": gain}
