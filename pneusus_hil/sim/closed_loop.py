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

from plant_emulator.integrator import rk4_hold, substeps_for
from plant_emulator.model import QuarterCar, State
from pneusus_hil.control.base import Controller, Measurement
from pneusus_hil.sim.scenario import Scenario

#: Columns every run records, in SI units.
PLANT_COLUMNS: tuple[str, ...] = (
    "time_s",
    "body_height_m",
    "body_velocity_m_s",
    "wheel_height_m",
    "wheel_velocity_m_s",
    "bellow_pressure_pa",
    "road_height_m",
    "sprung_mass_kg",
    "body_acceleration_m_s2",
    "relative_suspension_deflection",
    "relative_tire_force",
    "valve_voltage_v",
)

#: A state beyond these magnitudes counts as divergence (m, m/s, m, m/s, Pa).
_RUNAWAY_LIMITS = (1.0, 50.0, 1.0, 50.0, 1e8)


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
    duration = scenario.duration_s if duration_s is None else duration_s
    period_s = 1.0 / rate_hz
    step_count = round(duration * rate_hz) + 1
    substeps = substeps_for(period_s, scenario.maximum_plant_step_s)
    plant = QuarterCar(scenario.plant, scenario.road, scenario.mass)
    path = measurement_path or FullStateMeasurement()
    path.reset()
    controller.reset()
    columns: dict[str, np.ndarray] = {name: np.full(step_count, np.nan) for name in PLANT_COLUMNS}
    signal_columns: dict[str, np.ndarray] = {}
    state: State = scenario.initial_state
    divergence_time: float | None = None
    reason = ""
    report_every = max(1, step_count // 20)
    recorded = 0
    for index in range(step_count):
        t_s = index * period_s
        if not _state_is_sane(state):
            divergence_time, reason = t_s, "plant state non-finite or runaway"
            break
        output = controller.step(t_s, path.measure(t_s, state, plant))
        if not output.valid or not math.isfinite(output.valve_voltage_v):
            divergence_time, reason = t_s, "controller computation non-finite"
            break
        voltage = output.valve_voltage_v if actuator is None else actuator(output.valve_voltage_v)
        derived = plant.outputs(t_s, state)
        row = (
            t_s,
            *state,
            derived.road_height_m,
            derived.sprung_mass_kg,
            derived.body_acceleration_m_s2,
            derived.relative_suspension_deflection,
            derived.relative_tire_force,
            voltage,
        )
        for name, value in zip(PLANT_COLUMNS, row, strict=True):
            columns[name][index] = value
        for name, value in output.signals.items():
            column = signal_columns.get(name)
            if column is None:
                column = signal_columns[name] = np.full(step_count, np.nan)
            column[index] = value
        recorded = index + 1
        try:
            state = rk4_hold(plant.derivative, t_s, state, voltage, period_s, substeps)
        except (ArithmeticError, ValueError):
            divergence_time, reason = t_s + period_s, "plant integration overflowed"
            break
        if progress is not None and index % report_every == 0:
            progress(index / step_count)
    series = {name: values[:recorded] for name, values in {**columns, **signal_columns}.items()}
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
        divergence_time_s=divergence_time,
        divergence_reason=reason,
        metadata={"plant_substeps": float(substeps), "duration_s": duration},
    )


def _state_is_sane(state: State) -> bool:
    return all(
        math.isfinite(value) and abs(value) < limit
        for value, limit in zip(state, _RUNAWAY_LIMITS, strict=True)
    )
