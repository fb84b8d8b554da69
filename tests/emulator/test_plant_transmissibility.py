"""Plant check: the simulated quarter car against its hand-linearised transmissibility.

With u = 0, a constant sprung mass of 550 kg and p(t) = 0 (k_a stays), the nonlinear model of
``plant_emulator.model`` is integrated with ``rk4_hold`` over a 1 mm sine road. After the
transient has died out, the body-displacement amplitude ratio |Z_s / Z_r| and phase are fitted
by least squares over whole periods and compared with the frequency response of the model
linearised about the same equilibrium, computed independently with ``scipy.signal``.

Linearisation (by hand from eqs. 1-8, not by differentiating ``derivative``): at rest with
u = 0 the bellow pressure stays at its initial value P0, the body sits at the static deflection
delta = A_as P0 / (k_s + k_a) above the wheel and the bellow height is h0 = z_as0 + delta. The
pressure equation (8) linearises to dP/dt = -(gamma P0 / h0)(x2 - x4), an air spring of
stiffness gamma P0 A_as / h0 acting through the state P. The road enters through the tire force
k_t (x3 - z_r) + c_t (x4 - z_r'), so the response is H_zr(s) + s H_zr'(s).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import signal

from plant_emulator.integrator import rk4_hold
from plant_emulator.model import QuarterCar
from plant_emulator.parameters import PlantParameters
from plant_emulator.profiles import ConstantMass
from plant_emulator.road import SineRoad

MASS_KG = 550.0
PRESSURE_PA = 0.5e5  # the paper's initial bellow pressure
ROAD_AMPLITUDE_M = 0.001
PARAMETERS = PlantParameters(modelling_error_amplitude_m_s3=0.0)


def equilibrium(p: PlantParameters) -> tuple[float, float, float, float, float]:
    """State at rest on a flat road with u = 0 and the bellow at PRESSURE_PA."""
    deflection_m = p.bellow_area_m2 * PRESSURE_PA / (
        p.suspension_stiffness_n_m + p.pneumatic_stiffness_n_m
    )
    return (deflection_m, 0.0, 0.0, 0.0, PRESSURE_PA)


def linear_transmissibility(
    p: PlantParameters, frequency_hz: float, air_spring: bool = True
) -> complex:
    """Z_s / Z_r at ``frequency_hz`` of the model linearised about :func:`equilibrium`.

    ``air_spring=False`` drops the bellow's gamma P0 A_as / h0 stiffness (for the control test).
    """
    m, mu = MASS_KG, p.unsprung_mass_kg
    k = p.suspension_stiffness_n_m + p.pneumatic_stiffness_n_m
    c = p.suspension_damping_n_s_m
    kt, ct, area = p.tire_stiffness_n_m, p.tire_damping_n_s_m, p.bellow_area_m2
    height_m = p.bellow_initial_height_m + equilibrium(p)[0]
    # dP/dt per m/s of deflection rate:
    air = p.polytropic_index * PRESSURE_PA / height_m if air_spring else 0.0
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [-k / m, -c / m, k / m, c / m, area / m],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [k / mu, c / mu, -(k + kt) / mu, -(c + ct) / mu, -area / mu],
            [0.0, -air, 0.0, air, 0.0],
        ]
    )
    c_out = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
    omega = 2.0 * math.pi * frequency_hz
    responses = []
    for gain in (kt, ct):  # inputs z_r and z_r'
        b = np.array([[0.0], [0.0], [0.0], [gain / mu], [0.0]])
        system = signal.StateSpace(a, b, c_out, np.zeros((1, 1)))
        with warnings.catch_warnings():
            # The leading numerator coefficients of the converted transfer function are
            # round-off zeros (relative degree 2 and 3); scipy warns about them.
            warnings.simplefilter("ignore", signal.BadCoefficients)
            _, h = signal.freqresp(system, w=[omega])
        responses.append(complex(h[0]))
    return responses[0] + 1j * omega * responses[1]


def simulated_transmissibility(p: PlantParameters, frequency_hz: float) -> complex:
    """Fitted steady-state Z_s / Z_r of the nonlinear plant on a 1 mm sine road."""
    road = SineRoad(amplitude_m=ROAD_AMPLITUDE_M, frequency_hz=frequency_hz)
    plant = QuarterCar(p, road, ConstantMass(MASS_KG))
    period_s, duration_s, fit_from_s = 1e-3, 10.0, 5.0
    state = equilibrium(p)
    steps = round(duration_s / period_s)
    heights = np.empty(steps + 1)
    heights[0] = state[0]
    for k in range(steps):
        state = rk4_hold(plant.derivative, k * period_s, state, 0.0, period_s, 1)
        heights[k + 1] = state[0]
    times = np.arange(steps + 1) * period_s
    window = times >= fit_from_s  # 5 s: a whole number of periods at 1 and 3 Hz (+1 sample)
    omega = 2.0 * math.pi * frequency_hz
    basis = np.column_stack(
        [np.sin(omega * times[window]), np.cos(omega * times[window]), np.ones(window.sum())]
    )
    (sine, cosine, _), *_ = np.linalg.lstsq(basis, heights[window], rcond=None)
    # a sin + b cos = Im[(a + j b) e^{j w t}]: the complex ratio to the road sin(w t).
    return complex(sine, cosine) / ROAD_AMPLITUDE_M


@pytest.mark.parametrize("frequency_hz", [1.0, 3.0])
def test_simulated_transmissibility_matches_the_linear_model(frequency_hz: float) -> None:
    linear = linear_transmissibility(PARAMETERS, frequency_hz)
    simulated = simulated_transmissibility(PARAMETERS, frequency_hz)
    assert abs(simulated) == pytest.approx(abs(linear), rel=0.01)
    assert math.degrees(np.angle(simulated / linear)) == pytest.approx(0.0, abs=1.0)


@pytest.mark.parametrize("frequency_hz", [1.0, 3.0])
def test_the_check_sees_the_air_spring(frequency_hz: float) -> None:
    # Dropping the gamma P0 A_as / h0 stiffness of the pressure state moves the linear answer by
    # more than the 1 % tolerance, so the check above does test the bellow pressure equation.
    full = abs(linear_transmissibility(PARAMETERS, frequency_hz))
    without = abs(linear_transmissibility(PARAMETERS, frequency_hz, air_spring=False))
    assert abs(full / without - 1.0) > 0.01  # 10 % at 1 Hz, 1.1 % at 3 Hz
