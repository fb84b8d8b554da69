"""A wheel hop on the physical corner: the estimation stays finite and the daemon stays up.

Found by a random road off every shipped suite (`benchmarks/random_roads.py --seed 1217
--plant physical`, case r19): a 3.7 cm sine at 11.1 Hz (a corrugated road at speed; the tire
leaves the road, |RTF| 1.25) under a 507 kg car. The smooth-road detector that runs beside a
rough road level fed the stop force of its own deflection back into itself (times the mass
correction): an explicit cubic feedback. Its innovation power overflowed 3.5 s in, the sensor
path raised and the daemon stopped with an internal failure. The stops' force in the mass
correction is now the measured deflection's, the detector restarts when it leaves what a corner
can do, and a period whose arithmetic fails restarts the model (counted).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneusus_hil.can.codec import Codec
from pneusus_hil.estimation.model_based import ModelBasedEstimator
from pneusus_hil.sim.hil_reference import run_hil_reference, velocity_estimation_errors
from pneusus_hil.sim.scenario import scenario_from_mapping

REST = {"body_height_m": 0.0, "body_velocity_m_s": 0.0, "wheel_height_m": 0.0,
        "wheel_velocity_m_s": 0.0, "bellow_pressure_pa": 0.0}


def _wheel_hop(duration_s: float):
    return scenario_from_mapping({
        "base": "bump", "duration_s": duration_s, "plant": {"model": "physical"},
        "road": {"kind": "sine", "amplitude_m": 0.0366, "frequency_hz": 11.139},
        "mass": {"kind": "constant", "value_kg": 507.0}, "initial_state": REST,
    }, None, "wheel-hop")


@pytest.mark.parametrize("controller", ["proposed_road", "lqr"])
def test_the_sensor_path_rides_a_wheel_hop_with_a_finite_estimate(controller: str) -> None:
    """Before the fix both runs raised OverflowError at 3.47 s (period 1,736 at 500 Hz)."""
    result = run_hil_reference(_wheel_hop(4.5), controller, 500.0, Codec.from_dbc())
    assert result.divergence_time_s is None
    series = result.series
    assert series["time_s"][-1] == pytest.approx(4.5, abs=0.01)
    for name in ("estimated_body_velocity_m_s", "estimated_wheel_velocity_m_s"):
        assert np.all(np.isfinite(series[name])), name
    errors = velocity_estimation_errors(series)
    assert all(math.isfinite(value) for value in errors.values()), errors
    assert np.all(np.abs(series["valve_voltage_v"]) <= 10.0)


def test_a_failing_period_restarts_the_model_and_is_counted() -> None:
    """The safety net under the filter: an arithmetic failure inside a period restarts the
    model from the kinematic estimate instead of raising into the daemon's loop."""
    class Failing(ModelBasedEstimator):  # the compiled class's methods are not replaceable
        failing = False

        def _step(self, *arguments):  # type: ignore[no-untyped-def]
            if self.failing:
                raise OverflowError("cannot convert float infinity to integer")
            return super()._step(*arguments)

    estimator = Failing()
    dt_s = 0.002
    for step in range(400):  # settle on a slow sine
        t_s = step * dt_s
        estimate = estimator.update(0.01 * math.sin(2.0 * t_s), 0.01 * math.sin(2.0 * t_s), dt_s,
                                    bellow_pressure_pa=0.0)
    assert estimator.numeric_restarts == 0

    estimator.failing = True
    estimate = estimator.update(0.0101, 0.0101, dt_s, bellow_pressure_pa=0.0)
    assert estimator.numeric_restarts == 1
    assert math.isfinite(estimate.body_velocity_m_s)
    assert math.isfinite(estimate.wheel_velocity_m_s)
    estimator.failing = False
    estimate = estimator.update(0.0102, 0.0102, dt_s, bellow_pressure_pa=0.0)
    assert estimator.numeric_restarts == 1 and math.isfinite(estimate.body_velocity_m_s)
