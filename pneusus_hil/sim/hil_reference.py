"""The offline run that a lock-step HIL run over CAN must reproduce.

Same scenario and controller, the daemon's measurement path (wire quantisation of the sensor
frame, the daemon's model-based estimator built by
:func:`pneusus_hil.estimation.estimator_for`, unknown mass), its command path (the
pressure-range guard, the safety gate, wire quantisation of the valve command) and its
reaction to a saturated height (SAFE until back in range, :mod:`pneusus_hil.sim.
range_supervision`). The run's
series also hold what the controller was told of the velocities (:data:`ESTIMATED_COLUMNS`),
so that :func:`velocity_estimation_errors` can say how good the estimate was.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from plant_emulator.model import QuarterCar, State
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.control.base import Measurement, keep_pressure_in_band
from pneusus_hil.control.registry import make_controller
from pneusus_hil.daemon.safety_gate import SafetyGate, SafetyGateSettings
from pneusus_hil.estimation.measurement import controller_mass_kg, measurement_from_estimate
from pneusus_hil.estimation.model_based import estimator_for
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings
from pneusus_hil.sim.closed_loop import RunResult, run_closed_loop
from pneusus_hil.sim.measurement import SensorMeasurement
from pneusus_hil.sim.range_supervision import RangeSupervision
from pneusus_hil.sim.scenario import (
    Scenario,
    daemon_estimation_settings,
    daemon_static_pressure,
)

#: Series columns of the estimated velocities (m/s), one per control period like the plant's.
ESTIMATED_COLUMNS: dict[str, str] = {
    "body_velocity_m_s": "estimated_body_velocity_m_s",
    "wheel_velocity_m_s": "estimated_wheel_velocity_m_s",
}
#: Names of the estimation-error KPIs of :func:`velocity_estimation_errors`.
ESTIMATION_ERROR_KPIS: dict[str, str] = {
    "body_velocity_m_s": "body_velocity_estimation_error",
    "wheel_velocity_m_s": "wheel_velocity_estimation_error",
}
ESTIMATION_ERROR_SKIP_S = 0.5
"""The errors are measured after the first 0.5 s (the estimator's start and the plant's
initial release are not what the estimate on a road is judged by)."""


def run_hil_reference(
    scenario: Scenario,
    controller_name: str,
    rate_hz: float,
    codec: Codec,
    duration_s: float | None = None,
    safety: SafetyGateSettings | None = None,
    validator: VelocityEstimatorSettings | None = None,
    estimator: ModelBasedEstimatorSettings | None = None,
    observer: Callable[[float, State, Measurement], None] | None = None,
    static_pressure: StaticPressureSettings | None = None,
) -> RunResult:
    """Offline closed loop through exactly the daemon's measurement and command paths.

    ``validator`` configures the kinematic filter that validates the heights (the daemon's
    ``[validator]`` table), ``estimator`` replaces the model-based filter's model and tuning
    (the daemon's ``[estimator]``; default: the scenario controller's nominal model with the
    default tuning, as in the daemon).
    ``static_pressure`` is the daemon's ``[static_pressure]`` (default: what a daemon on the
    scenario's corner is configured with, :func:`~pneusus_hil.sim.scenario.
    daemon_static_pressure`). Without ``validator`` and ``estimator`` both are told the
    corner's height-sensor noise (:func:`~pneusus_hil.sim.scenario.
    daemon_estimation_settings`; 0.1 mm on the physical corner by default, none on the paper
    plant), as its daemon is.
    ``observer`` (if given) is called with the time, the true state and the controller's
    measurement of every period. The result's series include the estimated velocities
    (:data:`ESTIMATED_COLUMNS`).
    """
    period_s = 1.0 / rate_hz
    corner_estimator, corner_validator = daemon_estimation_settings(scenario)
    estimator = estimator or corner_estimator
    validator = validator or corner_validator
    pressure_low_pa, pressure_high_pa = codec.limits(SensorFrame, "bellow_pressure_pa")
    last_pressure_reading_pa = [0.0]

    def pressure_reading(value_pa: float) -> float:
        last_pressure_reading_pa[0] = reading = _sensor(codec, "bellow_pressure_pa", value_pa)
        return reading

    gate = SafetyGate(safety)
    model_estimator = estimator_for(scenario.controller, validator, estimator)

    def restart_measurement() -> Measurement:  # the daemon's re-engagement on a suspect estimate
        return measurement_from_estimate(model_estimator.restart(),
                                         path.static_pressure.deviation_pa,
                                         controller_mass_kg(model_estimator))

    controller = RangeSupervision(
        make_controller(controller_name, scenario.controller, rate_hz), restart_measurement,
        lambda: gate.previous_voltage_v, command_rate_limit_v_s=gate.settings.rate_limit_v_s,
        limits_m=codec.limits(SensorFrame, "body_height_m"),
    )
    path = SensorMeasurement(
        period_s,
        lambda value: controller.saw_height(_sensor(codec, "body_height_m", value)),
        pressure_reading,
        estimator=model_estimator,
        static_pressure=static_pressure or daemon_static_pressure(scenario),
    )

    def actuator(voltage_v: float) -> float:
        guarded_v = keep_pressure_in_band(  # the daemon's range guard
            voltage_v, last_pressure_reading_pa[0], pressure_low_pa, pressure_high_pa
        )
        gated = gate.step(guarded_v, period_s, controller.engaged).voltage_v
        return codec.quantize(ValveCommandFrame, "valve_voltage_v", gated)

    estimates: list[tuple[float, float]] = []

    def record(t_s: float, state: State, measurement: Measurement) -> None:
        estimates.append((measurement.body_velocity_m_s, measurement.wheel_velocity_m_s))
        if observer is not None:
            observer(t_s, state, measurement)

    result = run_closed_loop(scenario, controller, rate_hz, _ObservedPath(path, record),
                             duration_s, actuator=actuator)
    rows = len(result.series["time_s"])
    recorded = np.array(estimates[:rows], dtype=float).reshape(-1, 2)
    for index, name in enumerate(ESTIMATED_COLUMNS.values()):
        result.series[name] = recorded[:, index].copy()
    return result


def velocity_estimation_errors(
    series: dict[str, np.ndarray], skip_s: float = ESTIMATION_ERROR_SKIP_S,
) -> dict[str, float]:
    """RMS(estimated - true) / RMS(true) of the body and wheel velocity after ``skip_s``
    (dimensionless; NaN without estimates, samples or motion), keyed by
    :data:`ESTIMATION_ERROR_KPIS`."""
    errors: dict[str, float] = {}
    time_s = np.asarray(series["time_s"], dtype=float)
    after = time_s >= skip_s
    for true_name, estimated_name in ESTIMATED_COLUMNS.items():
        error = math.nan
        if estimated_name in series and np.any(after):
            truth = np.asarray(series[true_name], dtype=float)[after]
            estimate = np.asarray(series[estimated_name], dtype=float)[after]
            power = float(np.mean(truth**2))
            if power > 0.0 and np.all(np.isfinite(estimate)):
                error = math.sqrt(float(np.mean((estimate - truth) ** 2)) / power)
        errors[ESTIMATION_ERROR_KPIS[true_name]] = error
    return errors


class _ObservedPath:
    """A measurement path that reports each measurement to an observer."""

    def __init__(
        self, path: SensorMeasurement, observer: Callable[[float, State, Measurement], None]
    ) -> None:
        self.path = path
        self.observer = observer

    def reset(self) -> None:
        self.path.reset()

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        measurement = self.path.measure(t_s, state, plant)
        self.observer(t_s, state, measurement)
        return measurement


def _sensor(codec: Codec, field: str, value: float) -> float:
    """What the bus delivers: the value clipped to the sensor's DBC range (a saturating
    sensor, as the emulator does), then quantised exactly as on the wire."""
    low, high = codec.limits(SensorFrame, field)
    return codec.quantize(SensorFrame, field, min(max(value, low), high))
