"""The sweep's table: one row per planned run, written as Parquet with a CSV beside it.

Columns, in order:

* ``run`` (``<label>/<controller>@<rate>Hz``), ``label``, ``point``, ``sample``,
  ``controller``, ``rate_hz``, ``measurement_path`` (``full_state`` or ``sensor_path``),
  ``status`` (``ok``, ``diverged``, ``error``, ``lost``, ``pending``),
  ``wk_change_vs_passive``, ``error``, ``divergence_reason``, ``wall_time_s``, ``host``,
  ``key`` (the content hash the run is stored under);
* ``axis.<path>``: the value every axis gave this run (a whole-table axis such as ``mass`` as
  JSON text);
* ``scenario.<path>``: every field of the resolved scenario
  (:func:`pneusus_hil.sweep.identity.flatten_scenario`; ``scenario.duration_s`` is the
  simulated duration), null where the road or mass kind has no such field;
* every KPI of :func:`pneusus_hil.analysis.kpi.compute_kpis` (NaN where it does not exist,
  e.g. on an error row).

``wk_change_vs_passive`` = Wk / Wk_passive - 1 against the passive run on the same resolved
scenario and rate (every sample has its own); NaN when either run is not ``ok`` (a diverged
run's KPIs cover a different time span) or passive's Wk is 0.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pneusus_hil.analysis.kpi import KPI_DESCRIPTIONS
from pneusus_hil.sweep.run import (
    FULL_STATE,
    SENSOR_PATH,
    STATUS_OK,
    STATUS_PENDING,
    RunRecord,
)
from pneusus_hil.sweep.spec import REFERENCE_CONTROLLER, PlannedRun
from pneusus_hil.sweep.store import write_atomically

COMFORT_KPI = "rms_acceleration_iso_wk_m_s2"
WK_CHANGE = "wk_change_vs_passive"
IDENTITY_COLUMNS: tuple[str, ...] = (
    "run", "label", "point", "sample", "controller", "rate_hz", "measurement_path", "status",
    WK_CHANGE,
    "error", "divergence_reason", "wall_time_s", "host", "key",
)
Row = dict[str, Any]


def _axis_value(value: Any) -> Any:
    if isinstance(value, Mapping | list | tuple):
        return json.dumps(value, sort_keys=True)
    return value


def _pending(run: PlannedRun) -> RunRecord:
    return RunRecord(key=run.spec.key, status=STATUS_PENDING, error="not run yet",
                     controller=run.spec.controller, rate_hz=run.spec.rate_hz)


def sweep_rows(runs: Sequence[PlannedRun], records: Mapping[str, RunRecord]) -> list[Row]:
    """One row per planned run, in plan order (see the module docstring)."""
    kpi_names = list(KPI_DESCRIPTIONS)
    for record in records.values():
        kpi_names.extend(name for name in record.kpis if name not in kpi_names)
    passive_wk: dict[str, float] = {}
    for run in runs:
        if run.spec.controller == REFERENCE_CONTROLLER:
            record = records.get(run.spec.key)
            ok = record is not None and record.status == STATUS_OK
            passive_wk[run.scenario_key] = (record.kpis.get(COMFORT_KPI, math.nan) if ok
                                            else math.nan)
    rows: list[Row] = []
    for run in runs:
        record = records.get(run.spec.key) or _pending(run)
        wk = record.kpis.get(COMFORT_KPI, math.nan) if record.status == STATUS_OK else math.nan
        reference = passive_wk.get(run.scenario_key, math.nan)
        change = (wk / reference - 1.0
                  if math.isfinite(wk) and math.isfinite(reference) and reference > 0.0
                  else math.nan)
        row: Row = {
            "run": run.run_label,
            "label": run.label,
            "point": run.point,
            "sample": run.sample,
            "controller": run.spec.controller,
            "rate_hz": run.spec.rate_hz,
            "measurement_path": SENSOR_PATH if run.spec.sensor_path else FULL_STATE,
            "status": record.status,
            WK_CHANGE: change,
            "error": record.error,
            "divergence_reason": record.divergence_reason,
            "wall_time_s": record.wall_time_s,
            "host": record.host,
            "key": run.spec.key,
        }
        row.update({f"axis.{path}": _axis_value(value) for path, value in run.axes.items()})
        row.update({f"scenario.{path}": value for path, value in run.resolved.items()})
        row.update({name: float(record.kpis.get(name, math.nan)) for name in kpi_names})
        rows.append(row)
    return rows


def columns_of(rows: Sequence[Row]) -> list[str]:
    """Every column in first-seen order (identity, axes, scenario fields, KPIs)."""
    return list(dict.fromkeys(key for row in rows for key in row))


def to_arrow(rows: Sequence[Row], metadata: Mapping[str, str] | None = None) -> Any:
    """The rows as a ``pyarrow.Table`` (missing cells null; KPI and float columns float64)."""
    import pyarrow as pa

    columns: dict[str, Any] = {}
    for name in columns_of(rows):
        values = [row.get(name) for row in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            columns[name] = pa.array([None if v is None else str(v) for v in values],
                                     type=pa.string())
    table = pa.table(columns)
    if metadata:
        table = table.replace_schema_metadata({k: str(v) for k, v in metadata.items()})
    return table


def write_table(rows: Sequence[Row], directory: Path, stem: str = "sweep",
                metadata: Mapping[str, str] | None = None) -> tuple[Path, Path]:
    """``<stem>.parquet`` and ``<stem>.csv`` in ``directory``, each written atomically."""
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    table = to_arrow(rows, metadata)
    parquet_path = directory / f"{stem}.parquet"
    csv_path = directory / f"{stem}.csv"
    for path, writer in ((parquet_path, pq.write_table), (csv_path, pa_csv.write_csv)):
        temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            writer(table, str(temporary))
            write_atomically(path, temporary.read_bytes())
        finally:
            temporary.unlink(missing_ok=True)
    return parquet_path, csv_path


def read_table(path: Path) -> list[Row]:
    """A written Parquet table back as rows (for tests and later analysis)."""
    import pyarrow.parquet as pq

    return pq.read_table(str(path)).to_pylist()
