"""The daemon's measurement path, reproduced offline: quantised sensors plus the estimator.

A real corner measures the two heights and the bellow pressure; the velocities come from the
estimator and the sprung mass is unknown (the controller uses its nominal mass for x5). The
offline closed loop can apply exactly this path, so a lock-step HIL run over CAN and an offline
run of the same scenario see the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable

from plant_emulator.model import QuarterCar, State
from pneusus_hil.control.base import Measurement
from pneusus_hil.estimation.velocity import (
    VelocityEstimate,
    VelocityEstimator,
    VelocityEstimatorSettings,
)

Quantizer = Callable[[float], float]


def _identity(value: float) -> float:
    return value


class SensorMeasurement:
    """Heights and pressure through ``quantize_*`` (the codec's quantisation), velocities
    estimated from the quantised heights, the sprung mass left unknown.

    Args:
        period_s: sample period of the measurements (the control period).
        quantize_height: maps a true height in m to what the bus delivers.
        quantize_pressure: maps a true pressure in Pa to what the bus delivers.
        estimator_settings: tuning of the velocity estimator.
    """

    def __init__(
        self,
        period_s: float,
        quantize_height: Quantizer = _identity,
        quantize_pressure: Quantizer = _identity,
        estimator_settings: VelocityEstimatorSettings | None = None,
    ) -> None:
        self.period_s = period_s
        self.quantize_height = quantize_height
        self.quantize_pressure = quantize_pressure
        self.estimator = VelocityEstimator(estimator_settings)

    def reset(self) -> None:
        """Restart the estimator."""
        self.estimator.reset()

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """Quantised heights and pressure, estimated velocities, unknown mass."""
        body_m = self.quantize_height(state[0])
        wheel_m = self.quantize_height(state[2])
        estimate = self.estimator.update(body_m, wheel_m, self.period_s)
        return measurement_from_estimate(estimate, self.quantize_pressure(state[4]))


def measurement_from_estimate(estimate: VelocityEstimate, bellow_pressure_pa: float) -> Measurement:
    """The controller's measurement: filtered heights and estimated velocities, mass unknown.

    The estimator's filtered heights are used rather than the raw quantised ones: the
    command-filtered controllers differentiate their virtual controls twice, and a raw 0.1 mm
    quantisation step in x1 becomes a spike in x3c'. The daemon builds its measurement with
    this same function.
    """
    return Measurement(
        body_height_m=estimate.body_height_m,
        body_velocity_m_s=estimate.body_velocity_m_s,
        wheel_height_m=estimate.wheel_height_m,
        wheel_velocity_m_s=estimate.wheel_velocity_m_s,
        bellow_pressure_pa=bellow_pressure_pa,
        sprung_mass_kg=None,
    )
