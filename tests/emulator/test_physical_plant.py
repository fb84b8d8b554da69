"""The physical quarter car (plant_emulator.physical): rest, air balance, stiffness, valve, limits.

All runs are simulated time with the project's fixed-step RK4 (``rk4_hold``), 1 ms steps
unless stated. The ISO 6358 reference curve here is written independently of
``plant_emulator.pneumatics`` (numpy, straight from the standard's formula).
"""

from __future__ import annotations

import math
import random
from itertools import pairwise

import numpy as np
import pytest

from plant_emulator.integrator import rk4_hold
from plant_emulator.model import PlantOutputs, QuarterCar
from plant_emulator.ops import SCALAR_OPS, casadi_ops
from plant_emulator.parameters import PlantParameters
from plant_emulator.physical import STATE_NAMES, PhysicalQuarterCar
from plant_emulator.physical_parameters import PhysicalParameters, SensorParameters
from plant_emulator.physical_sensors import SensorModel
from plant_emulator.profiles import ConstantMass, StepMass
from plant_emulator.road import BumpRoad, FlatRoad
from pneusus_hil.errors import ConfigError

STEP_S = 1e-3
RHO0, T0 = 1.185, 293.15  # ISO 8778 reference atmosphere


def make_car(mass_kg: float = 550.0, road=None, **changes: object) -> PhysicalQuarterCar:
    return PhysicalQuarterCar(
        PhysicalParameters(**changes), road or FlatRoad(), ConstantMass(mass_kg)
    )


def simulate(car, state, voltage_of_t, duration_s, step_s=STEP_S, derivative=None, start_s=0.0):
    """Integrate with u held per step; returns the list of states (one per step, start incl.)."""
    derivative = derivative or car.derivative
    states = [tuple(state)]
    for k in range(round(duration_s / step_s)):
        t_s = start_s + k * step_s
        state = rk4_hold(derivative, t_s, state, voltage_of_t(t_s), step_s, 1)
        states.append(state)
    return states


def air_state(
    car: PhysicalQuarterCar, pressure_pa: float, spool: float, temperature_k: float | None = None
) -> tuple[float, ...]:
    """Rest geometry, the bellow at ``pressure_pa`` absolute (and ``temperature_k``), spool."""
    air_kg, constant = car.air_at(pressure_pa, car.parameters.bellow_initial_height_m,
                                  temperature_k)
    return (0.0, 0.0, 0.0, 0.0, air_kg, spool, constant)


def with_spool(state: tuple[float, ...], spool: float) -> tuple[float, ...]:
    return (*state[:5], spool, *state[6:])


def test_interface_and_static_operating_point():
    car = make_car()
    state = car.static_state(550.0)
    assert car.state_names == STATE_NAMES and len(state) == len(STATE_NAMES)
    assert state[:4] == (0.0, 0.0, 0.0, 0.0) and state[5] == 0.0
    p = car.parameters
    gauge_pa = car.sensor_values(0.0, state)[2]
    # A (P - P_atm) + F_0 = m_s g at rest, and the gauge reading is P - P_atm.
    assert p.bellow_area_m2 * gauge_pa + p.spring_force_at_ride_height_n == pytest.approx(
        550.0 * p.gravity_m_s2, rel=1e-12
    )
    assert car.bellow_pressure_deviation_pa(0.0, state) == pytest.approx(0.0, abs=1e-6)
    assert max(abs(v) for v in car.derivative(0.0, state, 0.0)) < 1e-9
    outputs = car.outputs(0.0, state)
    assert isinstance(outputs, PlantOutputs) and not outputs.wheel_lifted
    assert outputs.x5_m_s2 == pytest.approx(0.0, abs=1e-9)
    assert outputs.relative_tire_force == pytest.approx(0.0, abs=1e-12)
    assert outputs.tire_force_n == pytest.approx(610.0 * p.gravity_m_s2)
    # A heavier load needs more air (and a higher pressure) at the same ride height.
    heavy = car.static_state(700.0)
    assert heavy[4] > 1.4 * state[4]
    assert heavy[0] - heavy[2] == 0.0 and heavy[0] < 0.0  # the tire compresses more
    with pytest.raises(ValueError, match="between the atmosphere"):
        car.static_state(2000.0)  # would need more than the supply pressure


@pytest.mark.parametrize("mass", [ConstantMass(550.0), StepMass(550.0, 700.0, 0.5)])
def test_rest_has_no_drift_over_ten_seconds(mass):
    """At the reference load, and at 700 kg in coordinates of a 550 kg reference (from 1 s)."""
    car = PhysicalQuarterCar(PhysicalParameters(), FlatRoad(), mass)
    start = car.static_state(mass.mass_kg(1.0))
    states = simulate(car, start, lambda t: 0.0, 10.0, step_s=5e-3, start_s=1.0)
    drift_m = max(max(abs(s[0] - start[0]), abs(s[2] - start[2])) for s in states)
    assert drift_m < 1e-4
    assert states[-1][4] == start[4]  # valve closed: not a microgram of air moved


def test_air_mass_changes_by_exactly_the_integrated_valve_flow():
    car = make_car()
    sequence_v = (10.0, -10.0, 3.0, -0.15, 0.0, 6.0, -4.0, -10.0)

    def voltage(t_s):
        return sequence_v[min(int(t_s / 0.25), len(sequence_v) - 1)]

    def augmented(t_s, x, u):  # extra state: the time integral of the reported valve flow
        return (*car.derivative(t_s, x[:7], u), car.valve_mass_flow_kg_s(x[:7]))

    start = (*car.static_state(550.0), 0.0)
    states = simulate(car, start, voltage, 2.0, derivative=augmented)
    changes = [b[4] - a[4] for a, b in pairwise(states)]
    assert sum(abs(c) for c in changes) > 3e-3  # a real exchange of air, both ways
    assert max(changes) > 0.0 > min(changes)
    net_kg = states[-1][4] - start[4]
    integrated_kg = states[-1][7]
    assert abs(net_kg - integrated_kg) < 1e-6 * sum(abs(c) for c in changes)


@pytest.mark.parametrize(
    ("changes", "mass_kg"),
    [({}, 550.0), ({}, 700.0), ({"polytropic_index": 1.0}, 550.0),
     ({"reservoir_volume_m3": 0.002, "polytropic_index": 1.2}, 650.0)],
)
def test_small_signal_bellow_stiffness_is_n_p_a2_over_v(changes, mass_kg):
    car = make_car(mass_kg, **changes)
    p = car.parameters
    state = car.static_state(mass_kg)
    step_m = 1e-5
    forces = []
    for sign in (1.0, -1.0):
        moved = (state[0] + sign * step_m, *state[1:])
        forces.append(car.outputs(0.0, moved).bellow_force_n)
    stiffness = (forces[1] - forces[0]) / (2.0 * step_m)
    pressure_pa = car.pressure_pa(state)
    volume_m3 = p.bellow_area_m2 * p.bellow_initial_height_m + p.reservoir_volume_m3
    expected = p.polytropic_index * pressure_pa * p.bellow_area_m2**2 / volume_m3
    assert stiffness == pytest.approx(expected, rel=0.01)


def iso6358_reference(c, b, p1, t1, p2):
    """ISO 6358 mass flow (kg/s), choked and subsonic, written from the standard."""
    ratio = np.asarray(p2) / p1
    phi = np.where(ratio <= b, 1.0, np.sqrt(np.clip(1.0 - ((ratio - b) / (1.0 - b)) ** 2, 0, 1)))
    return c * RHO0 * p1 * np.sqrt(T0 / t1) * phi


@pytest.mark.parametrize("supply_pa", [5e5, 6.5e5, 8e5])
def test_valve_flow_follows_iso6358_when_filling(supply_pa):
    car = make_car(supply_pressure_pa=supply_pa)
    p = car.parameters
    ratios = np.linspace(0.15, 0.995, 60)
    flows = [car.valve_mass_flow_kg_s(air_state(car, r * supply_pa, 1.0)) for r in ratios]
    expected = iso6358_reference(
        p.valve_sonic_conductance_m3_s_pa, p.valve_critical_pressure_ratio, supply_pa,
        p.air_temperature_k, ratios * supply_pa,
    )
    assert np.any(ratios < p.valve_critical_pressure_ratio)  # choked points
    assert np.any(ratios > 0.9)  # deep subsonic points
    np.testing.assert_allclose(flows, expected, rtol=1e-9)
    # The laminar branch only acts within 0.1 % of equal pressures, and goes to 0 there.
    assert car.valve_mass_flow_kg_s(air_state(car, supply_pa, 1.0)) == pytest.approx(0, abs=1e-12)


@pytest.mark.parametrize(("bellow_pa", "air_k"), [(1.5e5, 250.0), (3.0e5, 293.15), (8e5, 330.0)])
def test_valve_flow_follows_iso6358_when_exhausting(bellow_pa, air_k):
    car = make_car()
    p = car.parameters
    state = air_state(car, bellow_pa, -1.0, temperature_k=air_k)
    assert car.air_temperature_k(state) == pytest.approx(air_k, rel=1e-12)
    expected = iso6358_reference(
        p.valve_sonic_conductance_m3_s_pa, p.valve_critical_pressure_ratio, bellow_pa, air_k,
        p.atmospheric_pressure_pa,
    )
    assert -car.valve_mass_flow_kg_s(state) == pytest.approx(float(expected), rel=1e-9)


def test_valve_dead_band_lag_and_full_opening_at_the_static_point():
    car = make_car()
    rest = car.static_state(550.0)
    for spool in (0.019, -0.019, 0.0):  # 0.19 V of 10 V: inside the +-0.2 V dead band
        assert car.valve_mass_flow_kg_s(with_spool(rest, spool)) == 0.0
    assert car.valve_mass_flow_kg_s(with_spool(rest, 0.03)) > 0.0
    full_kg_s = car.valve_mass_flow_kg_s(with_spool(rest, 1.0))
    assert full_kg_s == pytest.approx(0.015, rel=0.02)
    # First-order spool lag: 63 % of the step after one time constant (5 ms).
    states = simulate(car, rest, lambda t: 10.0, 0.005, step_s=1e-4)
    assert states[-1][5] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-4)


def test_air_heats_in_a_fast_fill_and_returns_to_ambient_at_rest():
    car = make_car()
    p = car.parameters
    rest = car.static_state(550.0)
    assert car.air_temperature_k(rest) == pytest.approx(p.air_temperature_k, rel=1e-12)
    states = simulate(car, rest, lambda t: 10.0 if t < 0.3 else 0.0, 15.0, step_s=2e-3)
    filled = states[150]  # end of the fill: faster than tau_th, nearly polytropic
    density_ratio = filled[4] / rest[4] * car.ride_volume_m3 / car.bellow.volume_m3(
        SCALAR_OPS, p.bellow_initial_height_m + filled[0] - filled[2])
    polytropic_k = p.air_temperature_k * density_ratio ** (p.polytropic_index - 1.0)
    assert car.air_temperature_k(filled) > p.air_temperature_k + 10.0
    assert car.air_temperature_k(filled) == pytest.approx(polytropic_k, rel=0.02)
    # Five thermal time constants later the closed bellow is back at T: P V = m R T.
    assert car.air_temperature_k(states[-1]) == pytest.approx(p.air_temperature_k, rel=0.01)
    assert states[-1][4] == states[200][4]  # spool closed within 0.1 s: no air moved since


def settled(states, window=500):
    tail = states[-window:]
    return all(all(math.isfinite(v) for v in s) for s in states) and max(
        abs(s[1]) + abs(s[3]) for s in tail
    ) < 5e-3


def test_valve_stuck_at_minus_ten_volts_drains_onto_the_bump_stop():
    car = make_car()
    p = car.parameters
    # On the elastic stop the body and wheel bounce together on the tire at about 2 Hz with a
    # damping ratio of only about 0.05 (c_t alone: the stiff stop bypasses the damper), hence 8 s.
    states = simulate(car, car.static_state(550.0), lambda t: -10.0, 8.0)
    assert settled(states)
    deflections = [s[0] - s[2] for s in states]
    assert -p.compression_stop_gap_m - 0.02 < deflections[-1] < -p.compression_stop_gap_m
    assert min(deflections) > -p.compression_stop_gap_m - 0.03  # no runaway through the stop
    assert car.sensor_values(8.0, states[-1])[2] < 2e3  # bellow down to about atmospheric


def test_valve_stuck_at_plus_ten_volts_fills_against_the_rebound_stop():
    car = make_car()
    p = car.parameters
    states = simulate(car, car.static_state(550.0), lambda t: 10.0, 8.0)
    assert settled(states)
    deflections = [s[0] - s[2] for s in states]
    assert p.rebound_stop_gap_m < deflections[-1] < p.rebound_stop_gap_m + 0.02
    assert max(deflections) < p.rebound_stop_gap_m + 0.03
    gauge_pa = car.sensor_values(8.0, states[-1])[2]
    assert 0.95 * (p.supply_pressure_pa - p.atmospheric_pressure_pa) < gauge_pa
    # Equalised with the supply (the orifice is two-way: bouncing pushes a little air back).
    assert car.pressure_pa(states[-1]) == pytest.approx(p.supply_pressure_pa, rel=1e-3)


def body_mode(jacobian: np.ndarray) -> tuple[float, float]:
    """(natural frequency Hz, damping ratio) of the slowest oscillatory mechanical mode."""
    eigenvalues = [e for e in np.linalg.eigvals(jacobian[:4, :4]) if e.imag > 1e-6]
    slowest = min(eigenvalues, key=abs)
    return abs(slowest) / (2.0 * math.pi), -slowest.real / abs(slowest)


def test_passive_body_mode_is_plausible_and_the_casadi_jacobian_gives_it():
    import casadi

    car = make_car()
    ops = casadi_ops()
    x = casadi.SX.sym("x", 7)
    rhs = car.rhs(ops, [x[i] for i in range(7)], 0.0, 0.0, 0.0, 550.0)
    jacobian = casadi.Function("body_jacobian", [x], [casadi.jacobian(casadi.vertcat(*rhs), x)])
    frequency_hz, damping = body_mode(np.array(jacobian(car.static_state(550.0))))
    assert 1.0 < frequency_hz < 1.3 and 0.15 < damping < 0.35
    # The paper plant at rest (P_as = 0): k_s + k_a = 19 kN/m only, a softer body mode.
    paper = PlantParameters()
    m, mu = 550.0, paper.unsprung_mass_kg
    k = paper.suspension_stiffness_n_m + paper.pneumatic_stiffness_n_m
    c = paper.suspension_damping_n_s_m
    kt, ct = paper.tire_stiffness_n_m, paper.tire_damping_n_s_m
    a = np.array([[0, 1, 0, 0], [-k / m, -c / m, k / m, c / m], [0, 0, 0, 1],
                  [k / mu, c / mu, -(k + kt) / mu, -(c + ct) / mu]])
    paper_hz, _ = body_mode(a)
    assert paper_hz < frequency_hz


def test_casadi_evaluation_equals_the_float_one_at_random_states():
    import casadi

    table = {"bellow_area_table_height_m": (0.10, 0.16, 0.20, 0.26),
             "bellow_area_table_area_m2": (0.0050, 0.0048, 0.0046, 0.0047)}
    ops = casadi_ops()
    generator = random.Random(7)
    for car in (make_car(), make_car(reservoir_volume_m3=0.001, **table)):
        x = casadi.SX.sym("x", 7)
        inputs = casadi.SX.sym("w", 4)  # valve voltage, road height, road velocity, sprung mass
        rhs = car.rhs(ops, [x[i] for i in range(7)], *[inputs[i] for i in range(4)])
        function = casadi.Function("f", [x, inputs], [casadi.vertcat(*rhs)])
        rest = car.static_state(550.0)
        for _ in range(200):
            state = (generator.uniform(-0.08, 0.08), generator.uniform(-1, 1),
                     generator.uniform(-0.05, 0.06), generator.uniform(-2, 2),
                     rest[4] * generator.uniform(0.25, 2.0), generator.uniform(-1.1, 1.1),
                     rest[6] * generator.uniform(0.8, 1.25))
            w = (generator.uniform(-12, 12), generator.uniform(-0.05, 0.05),
                 generator.uniform(-1, 1), generator.uniform(450, 700))
            scalar = car.rhs(SCALAR_OPS, state, *w)
            symbolic = np.array(function(state, w)).ravel()
            np.testing.assert_allclose(symbolic, scalar, rtol=1e-12, atol=1e-12)


def test_area_table_volume_is_the_integral_of_the_area():
    constant = make_car()
    flat_table = make_car(bellow_area_table_height_m=(0.1, 0.3),
                          bellow_area_table_area_m2=(0.0047, 0.0047))
    rest = constant.static_state(550.0)
    assert flat_table.derivative(0.0, rest, 3.0) == pytest.approx(
        constant.derivative(0.0, rest, 3.0), rel=1e-12, abs=1e-12
    )
    car = make_car(bellow_area_table_height_m=(0.12, 0.18, 0.24),
                   bellow_area_table_area_m2=(0.0052, 0.0047, 0.0045))
    bellow = car.bellow
    for height_m in (0.05, 0.13, 0.18, 0.2, 0.239, 0.3):
        step = 1e-6
        slope = (bellow.volume_m3(SCALAR_OPS, height_m + step)
                 - bellow.volume_m3(SCALAR_OPS, height_m - step)) / (2 * step)
        assert slope == pytest.approx(bellow.area_m2(SCALAR_OPS, height_m), rel=1e-6)
    assert car.ride_area_m2 == pytest.approx(0.0047)


def test_tire_lifts_off_on_a_large_bump_and_lands_again():
    car = make_car(road=BumpRoad(amplitude_m=0.08, length_m=1.0, speed_m_s=15.0, start_time_s=0.1))
    states = simulate(car, car.static_state(550.0), lambda t: 0.0, 1.5)
    lifted = [car.outputs(k * STEP_S, s).wheel_lifted for k, s in enumerate(states)]
    assert any(lifted) and not any(lifted[-500:])
    flight = [car.outputs(k * STEP_S, s) for k, s in enumerate(states) if lifted[k]]
    assert all(o.tire_force_n == 0.0 and o.relative_tire_force == 1.0 for o in flight)
    assert all(math.isfinite(v) for s in states for v in s)
    assert abs(states[-1][0]) < 0.01 and abs(states[-1][2]) < 0.005


def test_sensor_model_lag_noise_and_seed():
    quiet = SensorModel(SensorParameters(height_noise_std_m=0.0, pressure_noise_std_pa=0.0))
    assert quiet.sample((0.0, 0.0, 3e5), 1e-3) == (0.0, 0.0, 3e5)
    tau_s = 1.0 / (2.0 * math.pi * 100.0)
    readings = [quiet.sample((0.01, 0.0, 3e5), tau_s / 10) for _ in range(10)]
    assert readings[-1][0] == pytest.approx(0.01 * (1 - math.exp(-1.0)), rel=1e-9)
    assert readings[-1][2] == 3e5
    noisy = SensorModel(SensorParameters(seed=3))
    samples = np.array([noisy.sample((0.0, 0.0, 3e5), 1e-3) for _ in range(4000)])
    assert np.std(samples[:, 0]) == pytest.approx(1e-4, rel=0.1)
    assert np.std(samples[:, 2]) == pytest.approx(500.0, rel=0.1)
    noisy.reset()
    assert noisy.sample((0.0, 0.0, 3e5), 1e-3) == tuple(samples[0])


def test_parameters_from_table_validate_and_name_the_field():
    p = PhysicalParameters.from_table({"polytropic_index": 1.2, "supply_pressure_pa": 9e5})
    assert p.polytropic_index == 1.2 and p.supply_pressure_pa == 9e5
    with pytest.raises(ConfigError, match=r"plant\.polytropic_index"):
        PhysicalParameters.from_table({"polytropic_index": 1.5}, source="x.toml")
    with pytest.raises(ConfigError, match=r"plant\.supply_pressure_pa.*above"):
        PhysicalParameters.from_table({"supply_pressure_pa": 9e4})
    with pytest.raises(ConfigError, match="unknown field"):
        PhysicalParameters.from_table({"bellow_area": 0.01})
    table = PhysicalParameters.from_table(
        {"bellow_area_table_height_m": [0.1, 0.2], "bellow_area_table_area_m2": [0.005, 0.004]}
    )
    assert table.bellow_area_table_area_m2 == (0.005, 0.004)
    with pytest.raises(ConfigError, match="not both"):
        PhysicalParameters.from_table({"bellow_area_m2": 0.005,
                                       "bellow_area_table_height_m": [0.1, 0.2],
                                       "bellow_area_table_area_m2": [0.005, 0.004]})
    with pytest.raises(ConfigError, match="increasing"):
        PhysicalParameters.from_table({"bellow_area_table_height_m": [0.2, 0.1],
                                       "bellow_area_table_area_m2": [0.005, 0.004]})
    assert SensorParameters.from_table({"seed": 4}).seed == 4
    with pytest.raises(ConfigError, match=r"plant\.sensors\.pressure_noise_std_pa"):
        SensorParameters.from_table({"pressure_noise_std_pa": -1.0})


def test_the_paper_plant_still_runs_away_where_the_physical_one_does_not():
    """The motivation: a stuck -10 V valve in the paper plant drives the pressure unbounded."""
    paper = QuarterCar(PlantParameters(modelling_error_amplitude_m_s3=0.0), FlatRoad(),
                       ConstantMass(550.0))
    state = (0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(3000):
        state = rk4_hold(paper.derivative, k * STEP_S, state, -10.0, STEP_S, 1)
        if not all(math.isfinite(v) for v in state) or abs(state[0]) > 1.0:
            break
    assert not all(math.isfinite(v) for v in state) or abs(state[0]) > 0.1
