"""The offline run that a lock-step HIL run over CAN must reproduce.

Same scenario and controller, the daemon's measurement path (wire quantisation of the sensor
frame, the daemon's model-based estimator built by
:func:`pneusus_hil.estimation.estimator_for`, unknown mass) and its command path (safety gate,
wire quantisation of the valve command).
"""

from __future__ import annotations

from collections.abc import Callable

from plant_emulator.model import QuarterCar, State
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.registry import make_controller
from pneusus_hil.daemon.safety_gate import SafetyGate, SafetyGateSettings
from pneusus_hil.estimation.model_based import ModelBasedEstimatorSettings, estimator_for
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings
from pneusus_hil.sim.closed_loop import RunResult, run_closed_loop
from pneusus_hil.sim.measurement import SensorMeasurement
from pneusus_hil.sim.scenario import Scenario, daemon_static_pressure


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
    daemon_static_pressure`).
    ``observer`` (if given) is called with the time, the true state and the controller's
    measurement of every period, for example to measure the estimation error.
    """
    period_s = 1.0 / rate_hz
    path = SensorMeasurement(
        period_s,
        lambda value: _sensor(codec, "body_height_m", value),
        lambda value: _sensor(codec, "bellow_pressure_pa", value),
        estimator=estimator_for(scenario.controller, validator, estimator),
        static_pressure=static_pressure or daemon_static_pressure(scenario),
    )
    gate = SafetyGate(safety)

    def actuator(voltage_v: float) -> float:
        gated = gate.step(voltage_v, period_s, True).voltage_v
        return codec.quantize(ValveCommandFrame, "valve_voltage_v", gated)

    controller = make_controller(controller_name, scenario.controller, rate_hz)
    observed = path if observer is None else _ObservedPath(path, observer)
    return run_closed_loop(scenario, controller, rate_hz, observed, duration_s, actuator=actuator)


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
