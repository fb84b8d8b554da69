"""The daemon's estimator on rough roads: velocity errors, comfort against full state, cost.

    .venv/bin/python benchmarks/estimator_roads.py errors        # class x speed x rate, ~4 min
    .venv/bin/python benchmarks/estimator_roads.py robustness    # other speeds, seeds, masses..
    .venv/bin/python benchmarks/estimator_roads.py timing        # microseconds per update
    .venv/bin/python benchmarks/estimator_roads.py mass          # loads other than nominal, ~40 s

``errors``: ISO 8608 classes A-D at 10, 20 and 30 m/s (the suite's cases: 10 s, constant
550 kg, static-equilibrium start), each at 200, 500 and 1000 Hz through the daemon's
measurement and command paths (:func:`pneusus_hil.sim.hil_reference.run_hil_reference`: 10 um
heights, 10 Pa pressure, the model-based estimator with its defaults, the nominal mass, the
safety gate); the cell is the RMS body / wheel velocity error relative to the RMS true
velocity after the first 0.5 s. ``--estimator road_class=smooth`` (any ``[estimator]`` field)
shows another tuning, ``--controller`` another controller.

``robustness``: cases the defaults were not designed on (speeds 15 and 25 m/s, seeds 4-5,
class E at 10 m/s, bumps of other sizes, masses 450 and 700 kg, a paper-road start with a
fixed class), each with the Wk-weighted comfort of the sensor path against the full-state run
of the same controller (the suite's acceptance: within 10 %), the errors and the time the
adaptive filter spent on each road level.

``mass``: constant loads (``--masses``, default 300-900 kg) against the estimator's and the
controllers' nominal 550 kg on ISO 8608 class B and C at 20 m/s (seed ``--seed``, default 4),
500 Hz: the body-velocity error through the sensor path, the mass the controllers are told
at 1 s, 2 s and the end, and the Wk change against passive of ``--controllers`` (default
proposed_road, lqr) through the sensor path and on the full state.

``timing``: wall-clock microseconds per ``update`` (median, p99, max after the first sample),
replaying the measurements of a closed-loop run, per road. Nothing is asserted: these are
measurements. Run it on an idle machine; the numbers of a shared machine vary by tens of
percent.
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.can.codec import Codec
from pneusus_hil.control.parameters import NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.sim import hil_reference
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.sim.scenario import Scenario
from pneusus_hil.suite.definition import RoadCase, bump_case, iso8608_case, paper_cases

WK = "rms_acceleration_iso_wk_m_s2"


def estimator_settings(changes: Sequence[str]) -> ModelBasedEstimatorSettings:
    """The daemon's defaults with ``field=value`` changes (numbers or the road class)."""
    values: dict[str, Any] = {}
    for change in changes:
        name, _, text = change.partition("=")
        try:
            values[name] = float(text) if name != "road_class" else text
        except ValueError:
            raise SystemExit(f"--estimator {change!r}: need field=number") from None
        if name in ("filter_order", "road_levels_below_class_a", "road_levels_above_class_e"):
            values[name] = int(values[name])
    return ModelBasedEstimatorSettings.from_nominal(NominalModel(), **values)


class _Levels:
    """Records the road level the estimator of a run is at, per period."""

    def __init__(self) -> None:
        self.levels: list[int] = []
        self.estimator: ModelBasedEstimator | None = None

    def factory(self) -> Callable[..., ModelBasedEstimator]:
        original = hil_reference.estimator_for

        def build(*arguments: Any, **keywords: Any) -> ModelBasedEstimator:
            self.estimator = original(*arguments, **keywords)
            return self.estimator

        return build

    def observe(self, t_s: float, state: Any, measurement: Any) -> None:
        if self.estimator is not None and hasattr(self.estimator, "road_level"):
            self.levels.append(self.estimator.road_level)


def sensor_run(case: RoadCase, controller: str, rate_hz: float,
               settings: ModelBasedEstimatorSettings,
               observer: Callable[[float, Any, Any], None] | None = None,
               ) -> tuple[dict[str, float], list[int]]:
    """KPIs and velocity errors of ``case`` through the sensor path, and the levels;
    ``observer`` also sees every period (time, true state, the controller's measurement)."""
    scenario = case.scenario()
    levels = _Levels()

    def observe(t_s: float, state: Any, measurement: Any) -> None:
        levels.observe(t_s, state, measurement)
        if observer is not None:
            observer(t_s, state, measurement)

    original = hil_reference.estimator_for
    hil_reference.estimator_for = levels.factory()
    try:
        run = run_hil_reference(scenario, controller, rate_hz, Codec.from_dbc(),
                                estimator=settings, observer=observe)
    finally:
        hil_reference.estimator_for = original
    kpis = compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)
    kpis.update(velocity_estimation_errors(run.series))
    return kpis, levels.levels


def full_state_run(scenario: Scenario, controller: str, rate_hz: float) -> dict[str, float]:
    run = run_closed_loop(scenario, make_controller(controller, scenario.controller, rate_hz),
                          rate_hz)
    return compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)


def _percent(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{100.0 * value:.1f} %"


def errors(arguments: argparse.Namespace) -> None:
    settings = estimator_settings(arguments.estimator)
    rates = [float(rate) for rate in arguments.rates.split(",")]
    print(f"RMS velocity error / RMS velocity after 0.5 s, body / wheel; {arguments.controller},"
          f" seed {arguments.seed}, estimator road_class = {settings.road_class!r}")
    print()
    print("| class | speed | " + " | ".join(f"{rate:g} Hz" for rate in rates) + " |")
    print("|---|---:|" + "---:|" * len(rates))
    for road_class in arguments.classes.split(","):
        for speed in (float(v) for v in arguments.speeds.split(",")):
            cells = []
            for rate in rates:
                case = iso8608_case(road_class, speed, arguments.seed, arguments.duration_s)
                kpis, _ = sensor_run(case, arguments.controller, rate, settings)
                cells.append(f"{_percent(kpis['body_velocity_estimation_error'])} / "
                             f"{_percent(kpis['wheel_velocity_estimation_error'])}")
            print(f"| {road_class} | {speed:g} m/s | " + " | ".join(cells) + " |", flush=True)


def _with_mass(case: RoadCase, mass_kg: float) -> RoadCase:
    spec = dict(case.spec)
    spec["mass"] = {"kind": "constant", "value_kg": mass_kg}
    return RoadCase(f"{case.name}-{mass_kg:g}kg", case.group, spec)


def robustness_cases() -> list[tuple[RoadCase, float]]:
    """(case, rate) pairs the defaults were not tuned on."""
    cases: list[tuple[RoadCase, float]] = []
    cases += [(iso8608_case("C", speed, 1), 500.0) for speed in (15.0, 25.0)]
    cases += [(iso8608_case("B", speed, 1), 500.0) for speed in (15.0, 25.0)]
    cases += [(iso8608_case(road_class, 20.0, seed), 500.0)
              for road_class in ("B", "C") for seed in (4, 5)]
    cases += [(iso8608_case("E", 10.0, 1), 500.0), (iso8608_case("D", 30.0, 4), 500.0)]
    cases += [(bump_case(height, length, speed), 500.0)
              for height, length, speed in ((0.03, 3.0, 7.0), (0.1, 4.0, 8.0), (0.04, 1.0, 5.0),
                                            (0.06, 8.0, 15.0), (0.03, 10.0, 25.0))]
    cases += [(_with_mass(iso8608_case("C", 20.0, 1), mass), 500.0) for mass in (450.0, 700.0)]
    cases += [(_with_mass(bump_case(0.05, 5.0, 10.0), mass), 500.0) for mass in (450.0, 700.0)]
    cases += [(iso8608_case("C", 20.0, 1), 200.0), (iso8608_case("B", 20.0, 2), 200.0),
              (bump_case(0.05, 2.0, 5.0), 200.0), (bump_case(0.08, 5.0, 10.0), 200.0)]
    cases += [(paper_cases()[1], 500.0), (paper_cases()[2], 500.0)]
    return cases


def robustness(arguments: argparse.Namespace) -> None:
    settings = estimator_settings(arguments.estimator)
    print(f"{arguments.controller}, estimator road_class = {settings.road_class!r}; Wk ratio = "
          "Wk sensor path / Wk full state; errors after 0.5 s; levels: share of the periods "
          "after 0.5 s (0 = smooth road, class A = 7 at the default 20 m/s, C = 11)")
    print()
    print("| road | rate | Wk ratio | body error | wheel error | levels |")
    print("|---|---:|---:|---:|---:|---|")
    for case, rate in robustness_cases():
        kpis, levels = sensor_run(case, arguments.controller, rate, settings)
        full = full_state_run(case.scenario(), arguments.controller, rate)
        skip = round(0.5 * rate)
        counts = collections.Counter(levels[skip:])
        total = max(1, sum(counts.values()))
        shares = ", ".join(f"{level}: {count / total:.0%}"
                           for level, count in sorted(counts.items()) if count / total >= 0.05)
        print(f"| {case.name} | {rate:g} Hz | {kpis[WK] / full[WK]:.3f} | "
              f"{_percent(kpis['body_velocity_estimation_error'])} | "
              f"{_percent(kpis['wheel_velocity_estimation_error'])} | {shares} |", flush=True)


def _told_mass(masses: list[float]) -> Callable[[float, Any, Any], None]:
    """An observer that appends the mass the controller is told each period (kg; NaN where
    it is told none) to ``masses``."""

    def observe(t_s: float, state: Any, measurement: Any) -> None:
        told = measurement.sprung_mass_kg
        masses.append(math.nan if told is None else float(told))

    return observe


def mass(arguments: argparse.Namespace) -> None:
    settings = estimator_settings(arguments.estimator)
    controllers = arguments.controllers.split(",")
    rate = 500.0
    print(f"ISO 8608 class B / C at 20 m/s, seed {arguments.seed}, {rate:g} Hz, nominal "
          f"{settings.sprung_mass_kg:g} kg; body error after 0.5 s (of {controllers[0]}'s "
          "run); told mass at 1 s, 2 s, end; Wk change against passive, sensor path (full state)")
    print()
    print("| load | body-velocity error | told mass, kg | "
          + " | ".join(f"{name} sensor path (full state)" for name in controllers) + " |")
    print("|---|---:|---:|" + "---:|" * len(controllers))
    for load_kg in (float(value) for value in arguments.masses.split(",")):
        errors_text, told_text, cells = [], [], {name: [] for name in controllers}
        for road_class in ("B", "C"):
            case = _with_mass(iso8608_case(road_class, 20.0, arguments.seed,
                                           arguments.duration_s), load_kg)
            passive = full_state_run(case.scenario(), "passive", rate)[WK]
            for index, name in enumerate(controllers):
                masses: list[float] = []
                kpis, _ = sensor_run(case, name, rate, settings, _told_mass(masses))
                full = full_state_run(case.scenario(), name, rate)[WK]
                cells[name].append(f"{100 * (kpis[WK] / passive - 1):+.1f} "
                                   f"({100 * (full / passive - 1):+.1f}) %")
                if index == 0:
                    errors_text.append(_percent(kpis["body_velocity_estimation_error"]))
                    told = [masses[min(len(masses) - 1, round(t_s * rate) - 1)]
                            for t_s in (1.0, 2.0)] + [masses[-1]]
                    told_text.append("/".join(f"{value:.0f}" for value in told))
        print(f"| {load_kg:g} kg | {' / '.join(errors_text)} | {' ; '.join(told_text)} | "
              + " | ".join(" / ".join(cells[name]) for name in controllers) + " |", flush=True)


def _measurements(case: RoadCase, rate_hz: float, settings: ModelBasedEstimatorSettings,
                  controller: str) -> list[tuple[tuple[Any, ...], Mapping[str, Any]]]:
    """The (arguments, keywords) of every ``update`` call of a closed-loop run."""
    calls: list[tuple[tuple[Any, ...], Mapping[str, Any]]] = []
    original = hil_reference.estimator_for

    class Recorded:
        """The estimator with its ``update`` calls recorded (a compiled class: its methods
        cannot be replaced on the instance)."""

        def __init__(self, inner: ModelBasedEstimator) -> None:
            self.inner = inner

        def __getattr__(self, name: str) -> Any:
            return getattr(self.inner, name)

        def update(self, *values: Any, **named: Any) -> Any:
            calls.append((values, named))
            return self.inner.update(*values, **named)

    def build(*arguments: Any, **keywords: Any) -> Any:
        return Recorded(original(*arguments, **keywords))

    hil_reference.estimator_for = build
    try:
        run_hil_reference(case.scenario(), controller, rate_hz, Codec.from_dbc(),
                          estimator=settings)
    finally:
        hil_reference.estimator_for = original
    return calls


def timing(arguments: argparse.Namespace) -> None:
    settings = estimator_settings(arguments.estimator)
    print("| road | rate | first update (designs) ms | median us | p99 us | max us |")
    print("|---|---:|---:|---:|---:|---:|")
    for case in (paper_cases()[0], iso8608_case("C", 20.0, 1), bump_case(0.05, 2.0, 5.0)):
        for rate in (float(r) for r in arguments.rates.split(",")):
            calls = _measurements(case, rate, settings, arguments.controller)
            samples: list[float] = []
            for _ in range(arguments.repeat):
                estimator = ModelBasedEstimator(settings)
                for values, named in calls:
                    started = time.perf_counter_ns()
                    estimator.update(*values, **named)
                    samples.append(time.perf_counter_ns() - started)
            runs = np.array(samples, dtype=float).reshape(arguments.repeat, -1) / 1e3
            designs_ms = float(np.min(runs[:, :2].max(axis=1))) / 1e3
            steady = runs[:, 2:].ravel()
            print(f"| {case.name} | {rate:g} Hz | {designs_ms:.1f} | {np.median(steady):.1f} | "
                  f"{np.percentile(steady, 99):.1f} | {steady.max():.0f} |", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("errors", "robustness", "timing", "mass"))
    parser.add_argument("--controller", default="proposed_road")
    parser.add_argument("--rates", default="200,500,1000", help="Hz, comma separated")
    parser.add_argument("--classes", default="A,B,C,D")
    parser.add_argument("--speeds", default="10,20,30", help="m/s, comma separated")
    parser.add_argument("--seed", type=int, default=None,
                        help="road seed (default: 1; mass: 4)")
    parser.add_argument("--masses", default="300,350,400,450,500,600,700,900",
                        help="mass: loads in kg, comma separated")
    parser.add_argument("--controllers", default="proposed_road,lqr",
                        help="mass: controllers, comma separated")
    parser.add_argument("--duration-s", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3, help="timing: replays per road")
    parser.add_argument("--estimator", action="append", default=[],
                        help="an [estimator] change field=value (repeatable)")
    arguments = parser.parse_args(argv)
    if arguments.seed is None:
        arguments.seed = 4 if arguments.what == "mass" else 1
    {"errors": errors, "robustness": robustness, "timing": timing,
     "mass": mass}[arguments.what](arguments)
    return 0


if __name__ == "__main__":
    sys.exit(main())
