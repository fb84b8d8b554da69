"""What a worker executes: one run of a resolved specification, or a batch of them.

A :class:`RunSpec` is small and picklable: a scenario table in the scenario-file schema, a
controller name, a rate and the content key the planner computed (see
:mod:`pneusus_hil.sweep.identity`). :func:`run_one` builds the scenario and the controller where
it runs, simulates in simulated time and returns a :class:`RunRecord`; a run that diverges is a
record with status ``diverged`` (its KPIs cover the time before), a run that raises is a record
with status ``error`` and the exception in one line, never an exception out of the batch.

:func:`run_batch` is the Dask task: it first checks that this process runs the code the
planner hashed (:class:`CodeVersionMismatchError` otherwise: stored results would be filed under a
key they were not computed with), then runs every spec of the batch in order.

This file is one of the result sources of the code version: changing it changes every key.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.registry import make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.sim.scenario import scenario_from_mapping

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_ERROR = "error"
STATUS_LOST = "lost"
"""A run whose task was lost (worker killed, cluster gone): not stored, retried next time."""
STATUS_PENDING = "pending"
"""A run not executed in this invocation (stopped early): not stored, run next time."""


FULL_STATE, SENSOR_PATH = "full_state", "sensor_path"
"""The measurement paths a run can take (a table's ``measurement_path``)."""
SENSOR_PATH_COST = 1.3
"""A sensor-path run's wall time relative to the same full-state run (the estimator, measured
on the ISO and bump roads at 500 Hz: 1.2-1.4)."""


def keyed_scenario(resolved: Mapping[str, Any], sensor_path: bool) -> dict[str, Any]:
    """The resolved scenario as a run's key holds it: a sensor-path run's also names its
    measurement path (a full-state run's key is what it was before the sensor path existed)."""
    keyed = dict(resolved)
    if sensor_path:
        keyed["measurement_path"] = SENSOR_PATH
    return keyed


@dataclass(frozen=True)
class RunSpec:
    """One run to execute.

    Attributes:
        key: the content hash the result is stored under (:func:`identity.run_key`).
        scenario: a scenario table in the scenario-file schema (plain dicts, numbers, strings).
        controller: controller name (:data:`pneusus_hil.control.registry.CONTROLLER_NAMES`).
        rate_hz: control rate in Hz.
        name: the scenario's name (a label in errors; not part of the key).
        estimated_s: the planner's estimate of the run's wall time in s (batch sizing only).
        sensor_path: run through the daemon's measurement and command paths
            (:func:`pneusus_hil.sim.hil_reference.run_hil_reference`: wire quantisation, the
            model-based estimator, the nominal mass, the safety gate) instead of giving the
            controller the true states; the KPIs then include the velocity-estimation errors.
            The planner must put it into the key.
    """

    key: str
    scenario: Mapping[str, Any]
    controller: str
    rate_hz: float
    name: str = "sweep"
    estimated_s: float = 0.1
    sensor_path: bool = False


@dataclass
class RunRecord:
    """What one run produced (SI units; NaN where a KPI does not exist).

    Attributes:
        key: the run's content key.
        status: ``ok``, ``diverged``, ``error`` (stored), ``lost`` or ``pending`` (not
            stored).
        kpis: every KPI of :func:`pneusus_hil.analysis.kpi.compute_kpis` (empty on error).
        divergence_time_s: when the run diverged, None if it did not.
        divergence_reason: why (empty if it did not).
        error: the exception in one line (``Type: message``) for status ``error``.
        wall_time_s: how long the run took where it ran, in s.
        host: ``hostname:pid`` of the process that ran it.
        controller, rate_hz: what was run (for reading a stored record on its own).
        detail: the last lines of the traceback of an error (not in the table).
    """

    key: str
    status: str
    kpis: dict[str, float] = field(default_factory=dict)
    divergence_time_s: float | None = None
    divergence_reason: str = ""
    error: str = ""
    wall_time_s: float = 0.0
    host: str = ""
    controller: str = ""
    rate_hz: float = math.nan
    detail: str = ""


class CodeVersionMismatchError(RuntimeError):
    """A worker runs other code than the planner hashed (another pneusus-hil, other sources or
    other numeric libraries); its results would be stored under the wrong key."""


def _host() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def run_one(spec: RunSpec) -> RunRecord:
    """Run ``spec`` in simulated time; never raises for a failing run (status ``error``)."""
    started = time.perf_counter()
    try:
        scenario = scenario_from_mapping(dict(spec.scenario), None, spec.name)
        if spec.sensor_path:
            result = run_hil_reference(scenario, spec.controller, spec.rate_hz, Codec.from_dbc())
        else:
            controller = make_controller(spec.controller, scenario.controller, spec.rate_hz)
            result = run_closed_loop(scenario, controller, spec.rate_hz)
        kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
        if spec.sensor_path:
            kpis.update(velocity_estimation_errors(result.series))
    except Exception as error:
        return RunRecord(
            key=spec.key, status=STATUS_ERROR, error=_one_line(error),
            wall_time_s=time.perf_counter() - started, host=_host(),
            controller=spec.controller, rate_hz=spec.rate_hz,
            detail="".join(traceback.format_exception(error)[-3:]),
        )
    return RunRecord(
        key=spec.key,
        status=STATUS_OK if result.divergence_time_s is None else STATUS_DIVERGED,
        kpis={name: float(value) for name, value in kpis.items()},
        divergence_time_s=result.divergence_time_s,
        divergence_reason=result.divergence_reason,
        wall_time_s=time.perf_counter() - started,
        host=_host(),
        controller=spec.controller,
        rate_hz=spec.rate_hz,
    )


def run_batch(
    specs: Sequence[RunSpec], expected_version: Mapping[str, str] | None = None
) -> list[RunRecord]:
    """Run ``specs`` one after the other (a Dask task); checks the code version first."""
    if expected_version is not None:
        from pneusus_hil.sweep.identity import code_version, code_version_text

        own = code_version()
        if dict(own) != dict(expected_version):
            raise CodeVersionMismatchError(
                f"worker {_host()} runs {code_version_text(own)}, the sweep was planned with "
                f"{code_version_text(expected_version)}"
            )
    return [run_one(spec) for spec in specs]
