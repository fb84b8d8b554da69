"""Finished runs on disk: one small JSON file per run, named by its content key.

``DIR/<key[:2]>/<key>.json`` holds one :class:`~pneusus_hil.sweep.run.RunRecord` plus the
run's specification and code version, so a file explains itself. A file is written to a
temporary name in the same folder, flushed, fsynced and renamed over the final name
(``os.replace`` is atomic on POSIX), so a crash leaves either the whole file or none; stray
temporary files of a crashed writer are ignored and removed on the next open. Records with
status ``lost`` (the task, not the run, failed) or ``pending`` are never stored.

:class:`MemoryStore` is the same interface without files (the road suite without ``--out``
and tests).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import time
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

from pneusus_hil.sweep.run import STATUS_LOST, STATUS_PENDING, RunRecord, RunSpec

_NOT_STORED = (STATUS_LOST, STATUS_PENDING)

FORMAT_VERSION = 1
STRAY_AGE_S = 600.0
"""A temporary file older than this (s) is a crashed writer's and is removed on open."""


class ResultStore(Protocol):
    """Where finished runs are kept, by key."""

    def get(self, key: str) -> RunRecord | None:
        """The stored record of ``key``, None if there is none."""
        ...

    def put(self, record: RunRecord, spec: RunSpec, version: Mapping[str, str]) -> None:
        """Keep ``record`` (computed for ``spec`` with code ``version``)."""
        ...


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _json_value(item) for key, item in value.items()}
    return value


def record_document(
    record: RunRecord, spec: RunSpec, version: Mapping[str, str]
) -> dict[str, Any]:
    """The JSON document of a stored run (NaN as null)."""
    return {
        "format": FORMAT_VERSION,
        "record": _json_value(asdict(record)),
        "spec": {
            "scenario": dict(spec.scenario),
            "name": spec.name,
            "controller": spec.controller,
            "rate_hz": spec.rate_hz,
        },
        "code_version": dict(version),
    }


def record_from_document(document: Mapping[str, Any]) -> RunRecord:
    """The :class:`RunRecord` of a stored document (null back to NaN)."""
    values = dict(document["record"])
    values["kpis"] = {
        name: math.nan if value is None else float(value)
        for name, value in values.get("kpis", {}).items()
    }
    if values.get("rate_hz") is None:
        values["rate_hz"] = math.nan
    return RunRecord(**values)


class MemoryStore:
    """A store in this process only."""

    def __init__(self) -> None:
        self.records: dict[str, RunRecord] = {}

    def get(self, key: str) -> RunRecord | None:
        """The record of ``key`` if one was put."""
        return self.records.get(key)

    def put(self, record: RunRecord, spec: RunSpec, version: Mapping[str, str]) -> None:
        """Keep ``record`` (never a ``lost`` one)."""
        if record.status not in _NOT_STORED:
            self.records[record.key] = record


class DirectoryStore:
    """One JSON file per run under ``directory`` (see the module docstring)."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.unreadable: list[Path] = []
        now = time.time()
        for stray in self.directory.glob("*/.*.tmp"):
            with contextlib.suppress(OSError):
                if now - stray.stat().st_mtime > STRAY_AGE_S:
                    stray.unlink()

    def path(self, key: str) -> Path:
        """The file of ``key``."""
        return self.directory / key[:2] / f"{key}.json"

    def get(self, key: str) -> RunRecord | None:
        """The stored record of ``key``; an unreadable file counts as absent (and is noted in
        :attr:`unreadable`)."""
        path = self.path(key)
        try:
            document = json.loads(path.read_text())
            record = record_from_document(document)
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError):
            self.unreadable.append(path)
            return None
        return record if record.key == key else None

    def put(self, record: RunRecord, spec: RunSpec, version: Mapping[str, str]) -> None:
        """Write ``record`` atomically (never a ``lost`` one)."""
        if record.status in _NOT_STORED:
            return
        path = self.path(record.key)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(record_document(record, spec, version), indent=1, allow_nan=False,
                          sort_keys=True)
        write_atomically(path, text + "\n")


def write_atomically(path: Path, text: str | bytes) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    data = text.encode() if isinstance(text, str) else text
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                             dir=path.parent)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
