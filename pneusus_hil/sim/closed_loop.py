"""Offline closed loop: plant + measurement path + controller, stepped in simulated time.

At each control period k (t = k dt): measure the plant, step the controller with the time since
engagement, hold its valve command for one period (zero-order hold) while the plant is
integrated with RK4 substeps. Divergence (a non-finite or runaway state, or a controller that
reports ``valid=False``) ends the run early and is reported with its time, never raised.

Before the first step a run is checked: it must cover at least :data:`MINIMUM_CONTROL_PERIODS`
control periods (:func:`check_duration`), and its rows must fit in memory
(:mod:`pneusus_hil.sim.memory`); both are one-line errors.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from mypy_extensions import mypyc_attr

from plant_emulator.plants import SteppedPlant
from plant_emulator.stepper import PlantStepper
from pneusus_hil.control.base import Controller, Measurement
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.memory import (
    check_memory,
    count_signal_columns,
    estimate_memory,
    run_rows,
)
from pneusus_hil.sim.scenario import Scenario

_new_tuple = tuple.__new__

MINIMUM_RATE_HZ = 50.0
"""Lowest control rate of an offline run, in Hz."""
MAXIMUM_RATE_HZ = 20000.0
"""Highest control rate of an offline run, in Hz."""
MINIMUM_CONTROL_PERIODS = 10
"""Shortest offline run in control periods: fewer give KPIs of next to no samples."""


def check_duration(
    duration_s: float,
    rate_hz: float,
    duration_field: str = "duration_s",
    rate_field: str = "rate_hz",
    source: str | None = None,
) -> None:
    """Raise a ConfigError naming both fields when ``duration_s`` (s) is shorter than
    :data:`MINIMUM_CONTROL_PERIODS` periods of ``rate_hz`` (Hz)."""
    minimum_s = MINIMUM_CONTROL_PERIODS / rate_hz
    if duration_s < minimum_s * (1.0 - 1e-9):
        raise ConfigError(
            duration_field, duration_s,
            f"at least {MINIMUM_CONTROL_PERIODS} control periods at {rate_field} {rate_hz:g} Hz, "
            f"i.e. >= {minimum_s:g} s", source)


def initial_measurement(scenario: Scenario) -> Measurement:
    """The full-state measurement of ``scenario`` at t = 0 (to try a controller's first
    step)."""
    return Measurement(*scenario.initial_state, sprung_mass_kg=scenario.mass.mass_kg(0.0))


class MeasurementPath(Protocol):
    """Turns the true plant state into what the controller is told (sensors, estimator)."""

    def reset(self) -> None:
        """Forget any internal state (estimator)."""
        ...

    def measure(self, t_s: float, state: Sequence[float], plant: SteppedPlant) -> Measurement:
        """The measurement at ``t_s`` of ``state``."""
        ...


@mypyc_attr(allow_interpreted_subclasses=True)  # a base for other paths and laws
class FullStateMeasurement:
    """The paper's assumption: every state and the sprung mass m_s(t) are known exactly."""

    def __init__(self) -> None:
        self._plant: object = None
        self._design_state_is_state = False
        self._mass_kg: Callable[[float], float] = _no_mass

    def reset(self) -> None:
        """Nothing is measured differently after a reset (the plant's look-ups are kept)."""

    def measure(self, t_s: float, state: Sequence[float], plant: SteppedPlant) -> Measurement:
        """Exact design-model states (the paper plant's state itself; the physical corner's
        pressure as the deviation from the true load's static pressure) and the plant's mass."""
        if plant is not self._plant:  # the look-ups a period would repeat, once per plant
            self._plant = plant
            self._design_state_is_state = plant.design_state_is_state
            self._mass_kg = plant.mass.mass_kg
        design = state if self._design_state_is_state else plant.design_state(t_s, state)
        # Measurement(*design, sprung_mass_kg=...) without the named tuple's Python __new__
        return _new_tuple(Measurement, (*design, self._mass_kg(t_s)))


def _no_mass(t_s: float) -> float:
    """The mass look-up before the first measurement (never called)."""
    raise RuntimeError("no plant measured yet")


@mypyc_attr(native_class=False)  # a plain class when compiled: data, pickled
@dataclass
class RunResult:
    """Time series of one run (arrays of equal length, one row per control step)."""

    controller: str
    scenario: str
    rate_hz: float
    series: dict[str, np.ndarray]
    divergence_time_s: float | None = None
    divergence_reason: str = ""
    metadata: dict[str, float] = field(default_factory=dict)


ProgressCallback = Callable[[float], None]


class _SignalRecorder:
    """The controller's signals of every step as columns (NaN where a step did not report one).

    Each step's dict is kept as it is and written into the columns every :attr:`CHUNK` steps,
    one column at a time: the same values as writing each signal at each step, at a fraction
    of the cost, in bounded memory.
    """

    CHUNK = 128

    def __init__(self, step_count: int) -> None:
        self.step_count = step_count
        self._columns: dict[str, np.ndarray] = {}
        self._pending: list[Mapping[str, float]] = []
        self._start = 0

    def append(self, signals: Mapping[str, float]) -> None:
        """Record one step's signals."""
        pending = self._pending
        pending.append(signals)
        if len(pending) >= self.CHUNK:
            self._flush()

    def _flush(self) -> None:
        pending = self._pending
        if not pending:
            return
        start, stop = self._start, self._start + len(pending)
        nan = math.nan
        names = list(pending[0])
        block = _block_of_same_signals(pending, names)
        if block is not None:
            # Every step reported the same signals (the usual case): one block of rows, each
            # column a slice of it; the same floats as the general case.
            for index, name in enumerate(names):
                self._column(name)[start:stop] = block[:, index]
        else:
            for name in dict.fromkeys(itertools.chain.from_iterable(pending)):
                self._column(name)[start:stop] = [signals.get(name, nan) for signals in pending]
        self._start = stop
        pending.clear()

    def _column(self, name: str) -> np.ndarray:
        column = self._columns.get(name)
        if column is None:
            column = self._columns[name] = np.full(self.step_count, math.nan)
        return column

    def columns(self) -> dict[str, np.ndarray]:
        """Every signal's column (full length), in the order the signals first appeared."""
        self._flush()
        return self._columns


def _block_of_same_signals(
    steps: Sequence[Mapping[str, float]], names: Sequence[str]
) -> np.ndarray | None:
    """The steps' values of ``names`` as one (steps x names) array when every step reported
    exactly those signals (in any order), else None. Every step holds every name and their
    lengths add up to names x steps: then each step holds exactly these names."""
    count = len(names)
    if count == 0 or sum(map(len, steps)) != count * len(steps):
        return None
    try:
        rows = list(map(operator.itemgetter(*names), steps))  # one C call a step
    except KeyError:
        return None
    return np.array(rows, dtype=float).reshape(len(steps), count)


def run_closed_loop(
    scenario: Scenario,
    controller: Controller,
    rate_hz: float,
    measurement_path: MeasurementPath | None = None,
    duration_s: float | None = None,
    progress: ProgressCallback | None = None,
    actuator: Callable[[float], float] | None = None,
) -> RunResult:
    """Simulate ``controller`` on ``scenario`` at ``rate_hz`` and record every step.

    ``progress`` (if given) is called with the completed fraction about every 5 % of the run.
    ``actuator`` (if given) maps the controller's voltage to the one applied to the valve: the
    daemon's safety gate and the command's wire quantisation, so the offline loop can reproduce
    the HIL command path exactly.

    Raises a ConfigError for a run shorter than :data:`MINIMUM_CONTROL_PERIODS` periods and
    :class:`~pneusus_hil.sim.memory.RunTooLargeError` for one whose rows would not fit in
    memory, before anything is allocated.
    """
    length_s = scenario.duration_s if duration_s is None else duration_s
    check_duration(length_s, rate_hz)
    rows = run_rows(length_s, rate_hz)
    check_memory(
        estimate_memory(rows, [count_signal_columns(controller)]),
        f"the run of {controller.name} ({length_s:g} s at {rate_hz:g} Hz)")
    stepper = PlantStepper(scenario, 1.0 / rate_hz, duration_s)
    plant = stepper.plant
    path = measurement_path or FullStateMeasurement()
    path.reset()
    controller.reset()
    step_count = stepper.step_count
    signals = _SignalRecorder(step_count)
    report_every = max(1, step_count // 20)
    measure, step, advance = path.measure, controller.step, stepper.advance
    while not stepper.finished and stepper.check():
        index = stepper.index
        t_s = index * stepper.period_s
        output = step(t_s, measure(t_s, stepper.state, plant))
        if not output.valid or not math.isfinite(output.valve_voltage_v):
            stepper.diverge(t_s, "controller computation non-finite")
            break
        voltage = output.valve_voltage_v if actuator is None else actuator(output.valve_voltage_v)
        signals.append(output.signals)
        advance(voltage)
        if progress is not None and index % report_every == 0:
            progress(index / step_count)
    recorded = stepper.index
    series = {**stepper.series(),
              **{name: values[:recorded] for name, values in signals.columns().items()}}
    # KPIs judge the plant, not what the controller believed: the controller's own e1 (from its
    # measurement path) is kept as measured_tracking_error_m, tracking_error_m is the true one.
    if "tracking_error_m" in series:
        series["measured_tracking_error_m"] = series.pop("tracking_error_m")
    # The reference is the controller's x_d(t) where it reports one (it may move).
    reference_m = series.get("reference_height_m", scenario.controller.desired_height_m)
    series["tracking_error_m"] = series["body_height_m"] - reference_m
    return RunResult(
        controller=controller.name,
        scenario=scenario.name,
        rate_hz=rate_hz,
        series=series,
        divergence_time_s=stepper.divergence_time_s,
        divergence_reason=stepper.divergence_reason,
        metadata={"plant_substeps": float(stepper.substeps), "duration_s": stepper.duration_s},
    )
