"""After a run with a file sink: the estimator error, and one ``.rrd`` from the processes' parts.

Each process writes its own part (one file cannot take two writers). The estimator error needs
the daemon's estimate and the emulator's truth, which live in different processes, so it is
computed here, once, from both parts on the shared ``plant_time`` line (rows at the same
nanosecond), and written as a third part. ``rerun rrd optimize`` (the CLI of the installed
rerun-sdk) then joins the parts, blueprint included, into one recording file and compacts its
chunks (Rerun's object-store profile, chunks up to 2 MiB).

Measured on the 10 s demo at 500 Hz (one run each, this shared 2-core machine): ``rrd merge`` of
the parts as the logger wrote them before (one ``send_columns`` per 20-40 ms block) gave
5.27 MB in 2,002 chunks, and ``rerun rrd stats`` warned that it may be unoptimized; compaction
at the end alone 2.89 MB in 114 chunks (+0.33 s); the file sink sending 4,096-row blocks alone
2.84 MB in 149 chunks (1.9 times the lower bound, no warning); both 2.79 MB in 114 chunks
(+0.1 s). Both are kept: blocks make every part small (a daemon or emulator recording that is
never merged too), and the compaction keeps long runs at the lower bound, which blocks alone
would not. The blocks are now :data:`~pneusus_hil.telemetry.logger.FILE_BATCH_ROWS` (1,024)
rows, so the daemon stops in time on a busy machine; with the held plots recorded as runs and
the lighter quarter car the 10 s demo is 2.09 MB in 110 chunks (the lower bound), the 2 s demo
0.65 MB: the recording grows by 0.18 MB per simulated second on top of about 0.28 MB that
every file has once (blueprint, series styles, footer).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pneusus_hil.telemetry.layout import APPLICATION_ID, ESTIMATOR_ERROR_PLOT, PLANT_TIMELINE
from pneusus_hil.telemetry.readback import read_scalars

MERGE_TIMEOUT_S = 120.0

_PAIRS = (
    ("/estimator/body_velocity/daemon", "/estimator/body_velocity/emulator"),
    ("/estimator/wheel_velocity/daemon", "/estimator/wheel_velocity/emulator"),
)


@dataclass(frozen=True)
class MergeResult:
    """The merged file, or why there is none (then the parts are kept)."""

    path: Path | None
    error_rows: int
    problem: str = ""


def estimator_error(daemon_part: Path, emulator_part: Path) -> tuple[np.ndarray, np.ndarray]:
    """Plant times (ns) and (rows, 2) errors estimate − truth of x2 and x4 (m/s).

    Rows are the plant periods both parts have, matched by their exact nanosecond.
    """
    daemon = read_scalars(daemon_part)
    emulator = read_scalars(emulator_part)
    times: np.ndarray | None = None
    errors = []
    for estimate_entity, truth_entity in _PAIRS:
        if estimate_entity not in daemon or truth_entity not in emulator:
            return np.empty(0, dtype=np.int64), np.empty((0, len(_PAIRS)))
        estimate_t, estimate_v = daemon[estimate_entity].on(PLANT_TIMELINE)
        truth_t, truth_v = emulator[truth_entity].on(PLANT_TIMELINE)
        common, in_estimate, in_truth = np.intersect1d(
            estimate_t, truth_t, assume_unique=False, return_indices=True)
        if times is not None and not np.array_equal(times, common):
            raise ValueError("the estimator entities disagree on their plant times")
        times = common
        errors.append(estimate_v[in_estimate, 0] - truth_v[in_truth, 0])
    assert times is not None
    return times, np.column_stack(errors)


def write_error_part(path: Path, recording_id: str, times_ns: np.ndarray,
                     errors: np.ndarray) -> None:
    """The estimator error as a recording part of ``recording_id``."""
    import rerun as rr

    recording = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id,
                                   send_properties=False)
    recording.save(path)
    plot = ESTIMATOR_ERROR_PLOT
    recording.log(plot.entity, rr.SeriesLines(names=list(plot.names),
                                              colors=[list(c) for c in plot.colors]),
                  static=True)
    if len(times_ns):
        recording.send_columns(
            plot.entity,
            indexes=[rr.TimeColumn(PLANT_TIMELINE,
                                   duration=np.asarray(times_ns).astype("timedelta64[ns]"))],
            columns=rr.Scalars.columns(scalars=errors),
        )
    recording.flush(timeout_sec=10.0)
    recording.disconnect()


def merge_parts(parts: list[Path], output: Path, timeout_s: float = MERGE_TIMEOUT_S) -> str:
    """``rerun rrd optimize PARTS -o OUTPUT`` (merge and compact); returns ``""`` or the failure
    in one line."""
    command = [sys.executable, "-m", "rerun", "rrd", "optimize", *map(str, parts),
               "-o", str(output)]
    try:
        completed = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"rerun rrd optimize failed: {error}"
    if completed.returncode != 0:
        last = (completed.stderr.strip().splitlines() or ["no output"])[-1]
        return f"rerun rrd optimize failed (exit {completed.returncode}): {last}"
    return ""


def finish_recording(daemon_part: Path, emulator_part: Path, output: Path,
                     recording_id: str) -> MergeResult:
    """Estimator error plus merge of the parts into ``output``; the parts go on success."""
    parts = [part for part in (daemon_part, emulator_part) if part.is_file()]
    if not parts:
        return MergeResult(None, 0, "no telemetry part was written")
    error_rows = 0
    if len(parts) == 2:
        try:
            times_ns, errors = estimator_error(daemon_part, emulator_part)
            error_part = daemon_part.with_name("estimator_error.rrd")
            write_error_part(error_part, recording_id, times_ns, errors)
            parts.append(error_part)
            error_rows = len(times_ns)
        except (OSError, ValueError) as error:
            return MergeResult(None, 0, f"estimator error not computed: {error}")
    problem = merge_parts(parts, output)
    if problem:
        return MergeResult(None, error_rows, problem)
    for part in parts:
        part.unlink()
    return MergeResult(output, error_rows)
