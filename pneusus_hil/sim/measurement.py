"""The daemon's measurement path, reproduced offline: quantised sensors plus the estimator.

A real corner measures the two heights and the bellow pressure; the velocities come from the
estimator and the sprung mass is unknown (the controller uses its nominal mass for x5). The
offline closed loop can apply exactly this path, so a lock-step HIL run over CAN and an offline
run of the same scenario see the same numbers.

Two estimators can sit in the path: the daemon's :class:`ModelBasedEstimator` (heights and
pressure; :func:`pneusus_hil.sim.hil_reference.run_hil_reference` uses it), or, when none is
given, the kinematic :class:`VelocityEstimator` (heights only), kept for comparisons.
"""

from __future__ import annotations

from collections.abc import Callable

from plant_emulator.model import QuarterCar, State
from pneusus_hil.control.base import Measurement
from pneusus_hil.estimation.measurement import controller_mass_kg, measurement_from_estimate
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.estimation.static_pressure import StaticPressureEstimator, StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimator, VelocityEstimatorSettings

Quantizer = Callable[[float], float]


def _identity(value: float) -> float:
    return value


class SensorMeasurement:
    """Heights and pressure through ``quantize_*`` (the codec's quantisation), velocities
    estimated from them, the sprung mass left unknown.

    Args:
        period_s: sample period of the measurements (the control period).
        quantize_height: maps a true height in m to what the bus delivers.
        quantize_pressure: maps a true pressure in Pa to what the bus delivers.
        estimator_settings: tuning of the kinematic velocity estimator (used when
            ``estimator`` is None).
        estimator: the model-based estimator to run instead (it gets the quantised pressure
            too); the daemon's is :func:`pneusus_hil.estimation.estimator_for`.
        static_pressure: the daemon's static-pressure reference: the quantised gauge
            pressure minus it is the controllers' pressure (default ``zero``: the paper
            plant, whose gauge pressure is P_as).
    """

    def __init__(
        self,
        period_s: float,
        quantize_height: Quantizer = _identity,
        quantize_pressure: Quantizer = _identity,
        estimator_settings: VelocityEstimatorSettings | None = None,
        estimator: ModelBasedEstimator | None = None,
        static_pressure: StaticPressureSettings | None = None,
    ) -> None:
        self.period_s = period_s
        self.quantize_height = quantize_height
        self.quantize_pressure = quantize_pressure
        self.estimator: ModelBasedEstimator | VelocityEstimator = (
            estimator if estimator is not None else VelocityEstimator(estimator_settings)
        )
        self.static_pressure = StaticPressureEstimator(static_pressure)

    def reset(self) -> None:
        """Restart the estimator and the static-pressure reference."""
        self.estimator.reset()
        self.static_pressure.reset()

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """Quantised heights and pressure, estimated velocities, the identified mass."""
        body_read_m, wheel_read_m, gauge_read_pa = plant.sensor_reading(t_s, state)
        body_m = self.quantize_height(body_read_m)
        wheel_m = self.quantize_height(wheel_read_m)
        pressure_pa = self.static_pressure.update(  # gauge -> deviation from static
            self.quantize_pressure(gauge_read_pa), body_m, wheel_m, self.period_s)
        if isinstance(self.estimator, ModelBasedEstimator):
            estimate = self.estimator.update(
                body_m, wheel_m, self.period_s, bellow_pressure_pa=pressure_pa,
                static_pressure_pa=self.static_pressure.static_pressure_pa,
            )
        else:
            estimate = self.estimator.update(body_m, wheel_m, self.period_s)
        return measurement_from_estimate(estimate, pressure_pa, controller_mass_kg(self.estimator))


class NominalMassFullState:
    """True design-model states (the physical corner's pressure as the deviation from the true
    load's static pressure), the sprung mass unknown to the controller (its nominal mass)."""

    def reset(self) -> None:
        """Stateless."""

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """The design states at ``t_s``, no mass."""
        return Measurement(*plant.design_state(t_s, state), sprung_mass_kg=None)


class EstimatedPressureMeasurement:
    """True heights and velocities; the pressure as the static-pressure reference's deviation
    from the corner's sensor readings (what the daemon gets, without its height estimator); the
    mass unknown. Every period's pressure error (estimate - truth, Pa) is kept in
    ``errors_pa``.

    Args:
        settings: the static-pressure reference's settings (the corner's data).
        period_s: the control period in s.
    """

    def __init__(self, settings: StaticPressureSettings, period_s: float) -> None:
        self.estimator = StaticPressureEstimator(settings)
        self.period_s = period_s
        self.errors_pa: list[float] = []

    def reset(self) -> None:
        """Restart the reference and forget the errors."""
        self.estimator.reset()
        self.errors_pa.clear()

    def measure(self, t_s: float, state: State, plant: QuarterCar) -> Measurement:
        """The design heights and velocities at ``t_s`` with the estimated pressure deviation."""
        design = plant.design_state(t_s, state)
        body_m, wheel_m, gauge_pa = plant.sensor_reading(t_s, state)
        deviation_pa = self.estimator.update(gauge_pa, body_m, wheel_m, self.period_s)
        self.errors_pa.append(deviation_pa - design[4])
        return Measurement(*design[:4], deviation_pa, sprung_mass_kg=None)
