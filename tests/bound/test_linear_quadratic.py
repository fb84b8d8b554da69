"""On a case with a known answer the bound is that answer: the paper plant linearised at rest,
the valve limit out of reach and the quadratic cost give the discrete LQ optimum, computed here
independently as a batch least-squares problem (finite-difference Jacobians of the scalar
plant, exact zero-order-hold discretisation by the matrix exponential, numpy's lstsq)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import linalg

from plant_emulator.model import QuarterCar
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import FlatRoad
from plant_emulator.stepper import PlantStepper
from pneusus_hil.analysis.weighting import WEIGHTINGS
from pneusus_hil.bound.plant import LinearisedPlantModel, PaperPlantModel
from pneusus_hil.bound.problem import BoundSettings, WarmStart, solve_bound
from pneusus_hil.sim.scenario import paper_scenario

RATE_HZ = 200.0
DURATION_S = 2.0
VOLTAGE_BOUND_V = 1e4  # out of reach: the LQ optimum needs about 100 V at most


def _scenario():
    base = paper_scenario()
    return dataclasses.replace(
        base, road=FlatRoad(), mass=ConstantMass(550.0), duration_s=DURATION_S,
        plant=dataclasses.replace(base.plant, modelling_error_amplitude_m_s3=0.0))


def _finite_difference_model(car: QuarterCar) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, c_a) of the scalar plant at rest: x' = A x + B u, a = c_a x (central
    differences of ``derivative`` and ``outputs``)."""
    rest = np.zeros(5)
    steps = np.array([1e-6, 1e-5, 1e-6, 1e-5, 1.0])
    a = np.zeros((5, 5))
    c = np.zeros(5)
    for i in range(5):
        plus, minus = rest.copy(), rest.copy()
        plus[i] += steps[i]
        minus[i] -= steps[i]
        a[:, i] = (np.array(car.derivative(0.0, tuple(plus), 0.0))
                   - np.array(car.derivative(0.0, tuple(minus), 0.0))) / (2 * steps[i])
        c[i] = (car.outputs(0.0, tuple(plus)).body_acceleration_m_s2
                - car.outputs(0.0, tuple(minus)).body_acceleration_m_s2) / (2 * steps[i])
    b = (np.array(car.derivative(0.0, tuple(rest), 1.0))
         - np.array(car.derivative(0.0, tuple(rest), -1.0))) / 2.0
    return a, b, c


def batch_least_squares(car: QuarterCar, x0: np.ndarray, steps: int, period_s: float,
                        rate_weight_s2: float) -> tuple[float, np.ndarray]:
    """Wk RMS and u of min 1/(N+1) sum y_k^2 + w 1/(N-1) sum ((u_{k+1} - u_k)/T)^2."""
    a, b, c_a = _finite_difference_model(car)
    n = 5
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a * period_s
    block[:n, n] = b * period_s
    exponential = linalg.expm(block)
    a_d, b_d = exponential[:n, :n], exponential[:n, n]
    from scipy import signal

    a_w, b_w, c_w, d_w, _ = signal.cont2discrete(WEIGHTINGS["iso_wk"].state_space(), period_s,
                                                 method="foh")
    n_w = a_w.shape[0]
    # Augmented s = (x, z): s+ = Phi s + Gamma u, y = H s.
    phi = np.block([[a_d, np.zeros((n, n_w))], [b_w @ c_a[None, :], a_w]])
    gamma = np.concatenate([b_d, np.zeros(n_w)])
    h = np.concatenate([d_w[0, 0] * c_a, c_w[0]])
    free = np.zeros(steps + 1)
    forced = np.zeros((steps + 1, steps))
    s = np.concatenate([x0, np.zeros(n_w)])
    impulse = [gamma]
    for _ in range(steps):
        impulse.append(phi @ impulse[-1])
    for k in range(steps + 1):
        free[k] = h @ s
        s = phi @ s
        for j in range(k):
            forced[k, j] = h @ impulse[k - 1 - j]
    difference = (np.eye(steps, k=1) - np.eye(steps))[:-1] / period_s
    matrix = np.vstack([forced / math.sqrt(steps + 1),
                        math.sqrt(rate_weight_s2 / (steps - 1)) * difference])
    target = np.concatenate([-free / math.sqrt(steps + 1), np.zeros(steps - 1)])
    u, *_ = np.linalg.lstsq(matrix, target, rcond=None)
    y = free + forced @ u
    return float(np.sqrt(np.mean(y**2))), u


@pytest.mark.slow
def test_the_bound_of_the_linearised_plant_is_the_lq_optimum() -> None:
    scenario = _scenario()
    period_s = 1.0 / RATE_HZ
    stepper = PlantStepper(scenario, period_s)
    car = stepper.plant
    steps = stepper.step_count - 1
    settings = BoundSettings(compile="no")
    expected_wk, expected_u = batch_least_squares(car, np.array(scenario.initial_state), steps,
                                                  period_s, settings.rate_weight_s2)
    assert np.max(np.abs(expected_u)) < 0.2 * VOLTAGE_BOUND_V  # the limit is inactive
    linear = LinearisedPlantModel(PaperPlantModel(car), np.zeros(5), 0.0,
                                  PaperPlantModel(car).exogenous_inputs(0.0))
    # Warm start: the free (passive) response of the linear model.
    states = np.zeros((5, steps + 1))
    states[:, 0] = scenario.initial_state
    from plant_emulator.integrator import rk4_hold

    for k in range(steps):
        states[:, k + 1] = rk4_hold(linear.derivative, k * period_s, tuple(states[:, k]), 0.0,
                                    period_s, stepper.substeps)
    warm = WarmStart("passive", np.zeros(steps), states)
    solution = solve_bound(linear, scenario.initial_state, period_s, steps, stepper.substeps,
                           VOLTAGE_BOUND_V, warm, settings)
    assert solution.statistics.success
    # Acceptance asks for 1 %; the two agree to about 1e-8 (IPOPT tolerance).
    assert solution.weighted_rms_m_s2 == pytest.approx(expected_wk, rel=1e-4)
    # The commands agree too (RMS difference within 1 % of the RMS command).
    rms_u = float(np.sqrt(np.mean(expected_u**2)))
    assert float(np.sqrt(np.mean((solution.voltage_v[:-1] - expected_u) ** 2))) < 1e-3 * rms_u
