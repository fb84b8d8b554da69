"""Offline closed loop: plant + measurement path + controller, stepped in simulated time.

At each control period k (t = k dt): measure the plant, step the controller with the time since
engagement, hold its valve command for one period (zero-order hold) while the plant is
integrated with RK4 substeps. Divergence (a non-finite or runaway state, or a controller that
reports ``valid=False``) ends the run early and is reported with its time, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from plant_emulator.model import QuarterCar, State
from plant_emulator.stepper import PlantStepper
from pneusus_hil.control.base import Controller, Measurement
from pneusus_hil.sim.scenario import Scenario

MINIMUM_RATE_HZ = 50.0
"""Lowest control rate of an offline run, in Hz."""
MAXIMUM_RATE_HZ = 20000.0
"""Highest control rate of an offline run, in Hz."""


class MeasurementPath(Protocol):
    """Turns the true plant state into what the controller is told (sensors, estimator)."""

    def reset(self) -> None:
        """Forget any internal state (estimator)."""
        ...

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """The measurement at ``t_s`` of ``state``."""
        ...


class FullStateMeasurement:
    """The paper's assumption: every state and the sprung mass m_s(t) are known exactly."""

    def reset(self) -> None:
        """Stateless."""

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """Exact states and the plant's mass."""
        return Measurement(*state, sprung_mass_kg=plant.mass.mass_kg(t_s))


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
    """
    stepper = PlantStepper(scenario, 1.0 / rate_hz, duration_s)
    plant = stepper.plant
    path = measurement_path or FullStateMeasurement()
    path.reset()
    controller.reset()
    step_count = stepper.step_count
    signal_columns: dict[str, np.ndarray] = {}
    report_every = max(1, step_count // 20)
    while not stepper.finished and stepper.check():
        index, t_s = stepper.index, stepper.t_s
        output = controller.step(t_s, path.measure(t_s, stepper.state, plant))
        if not output.valid or not math.isfinite(output.valve_voltage_v):
            stepper.diverge(t_s, "controller computation non-finite")
            break
        voltage = output.valve_voltage_v if actuator is None else actuator(output.valve_voltage_v)
        for name, value in output.signals.items():
            column = signal_columns.get(name)
            if column is None:
                column = signal_columns[name] = np.full(step_count, np.nan)
            column[index] = value
        stepper.advance(voltage)
        if progress is not None and index % report_every == 0:
            progress(index / step_count)
    recorded = stepper.index
    series = {**stepper.series(),
              **{name: values[:recorded] for name, values in signal_columns.items()}}
    # KPIs judge the plant, not what the controller believed: the controller's own e1 (from its
    # measurement path) is kept as measured_tracking_error_m, tracking_error_m is the true one.
    if "tracking_error_m" in series:
        series["measured_tracking_error_m"] = series.pop("tracking_error_m")
    series["tracking_error_m"] = series["body_height_m"] - scenario.controller.desired_height_m
    return RunResult(
        controller=controller.name,
        scenario=scenario.name,
        rate_hz=rate_hz,
        series=series,
        divergence_time_s=stepper.divergence_time_s,
        divergence_reason=stepper.divergence_reason,
        metadata={"plant_substeps": float(stepper.substeps), "duration_s": stepper.duration_s},
    )
