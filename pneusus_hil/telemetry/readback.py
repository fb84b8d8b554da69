"""Reading a recording back: every ``Scalars`` entity of an ``.rrd`` as numpy arrays.

Used by the tests (entity paths, one row per period, values equal to the run's CSV) and by the
demo's post-run step (:mod:`pneusus_hil.telemetry.merge`). Times are integer nanoseconds per
time line, :data:`MISSING_TIME` where a row does not have that time line.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

SCALARS_COLUMN = "Scalars:scalars"
MISSING_TIME = np.iinfo(np.int64).min
"""Stands for "this row has no value on this time line"."""


@dataclass
class ScalarSeries:
    """All rows of one entity, sorted by ``order_timeline``.

    Attributes:
        entity: entity path (with the leading slash, as Rerun stores it).
        times_ns: time line name -> int64 nanoseconds per row (:data:`MISSING_TIME` if absent).
        values: (rows, series) float64.
    """

    entity: str
    times_ns: dict[str, np.ndarray]
    values: np.ndarray

    def on(self, timeline: str) -> tuple[np.ndarray, np.ndarray]:
        """Times (ns) and values of the rows that have ``timeline``, in time order."""
        times = self.times_ns.get(timeline)
        if times is None:
            return np.empty(0, dtype=np.int64), np.empty((0, self.values.shape[1]))
        present = times != MISSING_TIME
        order = np.argsort(times[present], kind="stable")
        return times[present][order], self.values[present][order]


def read_scalars(path: str | Path) -> dict[str, ScalarSeries]:
    """Every non-static ``Scalars`` entity of the first recording in ``path``."""
    from rerun.chunk import RrdReader

    pieces: dict[str, list[tuple[dict[str, np.ndarray], np.ndarray]]] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if SCALARS_COLUMN not in batch.schema.names or batch.num_rows == 0:
            continue
        times = {name: _nanoseconds(batch.column(name)) for name in chunk.timeline_names}
        pieces.setdefault(chunk.entity_path, []).append((times, _values(batch)))
    return {entity: _joined(entity, parts) for entity, parts in pieces.items()}


def static_entities(path: str | Path) -> set[str]:
    """Entity paths with static data (series names and colours, fixed drawings)."""
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(str(path)).stream() if chunk.is_static}


def entity_paths(path: str | Path) -> set[str]:
    """Every entity path in the first recording of ``path``."""
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(str(path)).stream()}


def _nanoseconds(column: pa.Array | pa.ChunkedArray) -> np.ndarray:
    as_int = pc.fill_null(column.cast(pa.int64()), MISSING_TIME)
    return np.asarray(as_int.to_numpy(zero_copy_only=False), dtype=np.int64)


def _values(batch: pa.RecordBatch) -> np.ndarray:
    column = batch.column(SCALARS_COLUMN)
    lengths = np.asarray(pc.list_value_length(column).to_numpy(zero_copy_only=False))
    flat = np.asarray(pc.list_flatten(column).to_numpy(zero_copy_only=False), dtype=float)
    width = int(lengths.max()) if lengths.size else 0
    if lengths.size and np.all(lengths == width):
        return flat.reshape(len(lengths), width)
    padded = np.full((len(lengths), width), np.nan)
    offsets = np.concatenate(([0], np.cumsum(lengths)))
    for row, (start, stop) in enumerate(itertools.pairwise(offsets)):
        padded[row, : stop - start] = flat[start:stop]
    return padded


def _joined(entity: str, parts: list[tuple[dict[str, np.ndarray], np.ndarray]]) -> ScalarSeries:
    timelines = sorted({name for times, _ in parts for name in times})
    width = max(values.shape[1] for _, values in parts)
    times_ns = {
        name: np.concatenate([
            times.get(name, np.full(len(values), MISSING_TIME, dtype=np.int64))
            for times, values in parts
        ])
        for name in timelines
    }
    values = np.concatenate([
        np.pad(values, ((0, 0), (0, width - values.shape[1])), constant_values=np.nan)
        for _, values in parts
    ])
    return ScalarSeries(entity, times_ns, values)
