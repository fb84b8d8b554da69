"""Speed work must not change results (issue 15, item 5): stored KPIs of the untouched code.

``data/results_unchanged.json`` was written by :func:`generate` from the code before any
throughput work (commit 73951fd): every controller at 1 kHz on the paper scenario and on the
built-in ISO 8608 class C road (seed 1, 20 m/s). For each run it holds every KPI of
:func:`~pneusus_hil.analysis.kpi.compute_kpis`, the divergence time, and per recorded column
the sum, the sum of absolute values and the last value (so a change that the KPIs happen to
hide still shows). Every number must equal the stored one within 1e-9 relative. Only
``proposed_road``'s entries were written again since, each time for an intended change of its
law (its 4 Hz reference pre-filter; the model-based rate of its velocity-error term; its
reference's cut-off moving continuously between the schedule's tables; its funnel re-planning
at 0.8 of the bound), and only they changed; and ``iso8608-c/backstepping`` and
``iso8608-c/proposed`` once, for the collapse floor of every active controller's pressure guard
(:class:`~pneusus_hil.control.base.PressureGuard`), the only entries it changed.

The array form of the RBF energies (:class:`~pneusus_hil.control.rbf.NestedEnergies`, for the
proposed controller's step cost) changed them by rounding and so rewrote three entries whose
runs amplify rounding: ``iso8608-c/proposed`` (the paper's x_d = 0 law on a rough road,
saturated most of the time: with the code before, scaling both energies by 1 + k 2^-52, k =
+-1..5, gave Wk 0.7246-0.7450 m/s^2 and valve total variation 4,799-5,004 V where the stored
run had 0.7284 and 4,834; the array form gives 0.7344 and 4,737), and both
``proposed_paper_literal`` entries, whose KPIs and divergence times did not change, only the
digests of the values at divergence (1e116-1e198). Every other entry, the paper scenario's
included, is unchanged within 1e-9. Those three were written again when the pair went back to
the layers' own loops (one pass over the nodes, compiled: the same floats as
:meth:`~pneusus_hil.control.rbf.GaussianLayer.energy`), and ``iso8608-c/proposed`` is again
the loop's run (Wk 0.7284 m/s^2, valve total variation 4,834 V); nothing else moved.
The ride-height balance of the road-ready controllers
(:mod:`pneusus_hil.control.balance`, an intended change of their law) rewrote
``paper/proposed_road``, ``paper/skyhook``, ``paper/lqr`` (the paper scenario's start away
from the design height; Wk 0.101668 -> 0.101664, 0.078090 -> 0.078221, 0.114086 -> 0.114092
m/s^2) and ``iso8608-c/skyhook`` (its digests; its KPIs within 1e-6). proposed_road's
reference starting on the body (reference ``start = "body"``, an intended change of its law)
rewrote ``paper/proposed_road`` (the paper scenario starts 5 cm above the wheel; Wk 0.101664 ->
0.100273 m/s^2 at 1 kHz, re-plans 438 -> 301); ``iso8608-c/proposed_road`` starts at rest and did
not change. proposed_road's auxiliary system for the valve's bound (``saturation_compensation =
"auxiliary"``, an intended change of its law) rewrote both proposed_road entries (Wk at 1 kHz:
paper 0.100273 -> 0.100022 m/s^2, re-plans 301 -> 324; ISO C 0.48110 -> 0.46113, 417 -> 364);
the entries before it are kept as ``<scenario>/proposed_road:saturation_compensation=off``,
and that option must still give them.

Regenerate only for an intended change of results, every run or the runs named::

    PYTHONPATH=$PWD .venv/bin/python tests/sim/test_results_unchanged.py [scenario/controller ...]
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import BUILTIN_SCENARIOS

DATA = Path(__file__).with_name("data") / "results_unchanged.json"
RATE_HZ = 1000.0
SCENARIOS = ("paper", "iso8608-c")
RELATIVE = 1e-9
ABSOLUTE = 1e-12
"""Absolute floor for values that are (next to) zero, in their own SI unit."""

#: The runs of the fast tier; the rest are ``slow``.
FAST = {("paper", "proposed"), ("paper", "passive"), ("iso8608-c", "proposed_road"),
        ("iso8608-c", "proposed_road:saturation_compensation=off")}

#: Controllers stored with one option of their ``[controller.<name>]`` table changed, as
#: ``name:option=value``: the law before an intended change, which the option keeps.
OPTION_RUNS = ("proposed_road:saturation_compensation=off",)


def _controller(scenario: Any, controller_name: str) -> Any:
    """The controller of ``controller_name`` (``name`` or ``name:option=value``) for
    ``scenario`` at :data:`RATE_HZ`."""
    name, _, option = controller_name.partition(":")
    parameters = scenario.controller
    if option:
        field, value = option.split("=")
        table = getattr(parameters, name)
        parameters = dataclasses.replace(
            parameters, **{name: dataclasses.replace(table, **{field: value})})
    return make_controller(name, parameters, RATE_HZ)


def _float(value: float) -> float | str:
    return value if math.isfinite(value) else repr(value)


def run_summary(scenario_name: str, controller_name: str) -> dict[str, Any]:
    """KPIs, divergence time and column digests of one run at :data:`RATE_HZ`."""
    scenario = BUILTIN_SCENARIOS[scenario_name]()
    controller = _controller(scenario, controller_name)
    result = run_closed_loop(scenario, controller, RATE_HZ)
    kpis = compute_kpis(result.series, kpi_settings_for(scenario), result.divergence_time_s)
    columns = {}
    for name, values in sorted(result.series.items()):
        values = np.asarray(values, dtype=float)
        columns[name] = {
            "rows": int(values.size),
            "sum": _float(float(np.sum(values))),
            "sum_abs": _float(float(np.sum(np.abs(values)))),
            "last": _float(float(values[-1])) if values.size else "nan",
        }
    return {
        "divergence_time_s": result.divergence_time_s,
        "divergence_reason": result.divergence_reason,
        "kpis": {name: _float(float(value)) for name, value in sorted(kpis.items())},
        "columns": columns,
    }


def generate(keys: list[str] | None = None) -> None:
    """Write :data:`DATA` from the current code: every run, or only the ``scenario/controller``
    ``keys`` named (the other entries stay as stored)."""
    every = [f"{scenario}/{controller}" for scenario in SCENARIOS
             for controller in (*CONTROLLER_NAMES, *OPTION_RUNS)]
    unknown = sorted(set(keys or ()) - set(every))
    if unknown:
        raise SystemExit(f"unknown run(s) {', '.join(unknown)}; known: {', '.join(every)}")
    stored = json.loads(DATA.read_text())["runs"] if keys else {}
    for key in keys or every:
        scenario, controller = key.split("/")
        stored[key] = run_summary(scenario, controller)
    DATA.parent.mkdir(exist_ok=True)
    DATA.write_text(json.dumps({"rate_hz": RATE_HZ, "runs": stored}, indent=1, sort_keys=True)
                    + "\n")


def _close(actual: Any, expected: Any, scale: float = 0.0) -> bool:
    """Equal within :data:`RELATIVE` of the value, or of ``scale`` (a column's sum is judged
    against its sum of absolute values: cancellation can make the sum itself tiny)."""
    if isinstance(expected, str) or isinstance(actual, str):
        return str(actual) == str(expected)
    if expected is None or actual is None:
        return actual is expected
    return math.isclose(actual, expected, rel_tol=RELATIVE,
                        abs_tol=max(ABSOLUTE, RELATIVE * scale))


def _scale(key: str, values: dict[str, Any]) -> float:
    scale = values.get("sum_abs") if key == "sum" else None
    return scale if isinstance(scale, float) else 0.0


def _differences(actual: dict[str, Any], expected: dict[str, Any], prefix: str = "") -> list[str]:
    found = []
    if actual.keys() != expected.keys():
        found.append(f"{prefix}keys {sorted(actual.keys() ^ expected.keys())}")
    for key in expected.keys() & actual.keys():
        a, e = actual[key], expected[key]
        if isinstance(e, dict):
            found += _differences(a, e, f"{prefix}{key}.")
        elif not _close(a, e, _scale(key, expected)):
            found.append(f"{prefix}{key}: {a!r} != stored {e!r}")
    return found


def _cases() -> list[Any]:
    return [
        pytest.param(scenario, controller, id=f"{scenario}-{controller}",
                     marks=() if (scenario, controller) in FAST else pytest.mark.slow)
        for scenario in SCENARIOS
        for controller in (*CONTROLLER_NAMES, *OPTION_RUNS)
    ]


@pytest.fixture(scope="module")
def stored() -> dict[str, Any]:
    data = json.loads(DATA.read_text())
    assert data["rate_hz"] == RATE_HZ
    return data["runs"]


@pytest.mark.parametrize(("scenario", "controller"), _cases())
def test_results_equal_the_stored_ones(stored: dict[str, Any], scenario: str,
                                       controller: str) -> None:
    expected = stored[f"{scenario}/{controller}"]
    actual = json.loads(json.dumps(run_summary(scenario, controller)))
    assert _differences(actual, expected) == []


def test_every_controller_and_scenario_is_stored(stored: dict[str, Any]) -> None:
    assert set(stored) == {f"{s}/{c}" for s in SCENARIOS
                           for c in (*CONTROLLER_NAMES, *OPTION_RUNS)}


if __name__ == "__main__":
    sys.exit(generate(sys.argv[1:] or None))
