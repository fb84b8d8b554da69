"""The pieces of the bound's problem are the emulator's and the KPI's (fast, no solve)."""

from __future__ import annotations

import dataclasses
import math

import casadi
import numpy as np
import pytest

from plant_emulator.integrator import rk4_hold, substeps_for
from plant_emulator.model import QuarterCar
from plant_emulator.ops import casadi_ops
from plant_emulator.physical import PhysicalQuarterCar
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.profiles import ConstantMass, SineMass
from plant_emulator.road import BumpRoad, Iso8608Road
from pneusus_hil.analysis.weighting import WEIGHTINGS
from pneusus_hil.bound import problem
from pneusus_hil.bound.plant import PaperPlantModel, PhysicalPlantModel, optimisable_plant
from pneusus_hil.bound.problem import (
    BoundSettings,
    discrete_weighting,
    filter_states,
    interval_map,
    stage_times,
)
from pneusus_hil.bound.run import share_of_achievable
from pneusus_hil.sim.scenario import paper_scenario


def _stage_inputs(model, t_s: float, period_s: float, substeps: int) -> np.ndarray:
    return np.array([v for t in stage_times(t_s, period_s, substeps)
                     for v in model.exogenous_inputs(t)])


@pytest.mark.parametrize("rate_hz", [200.0, 500.0, 1000.0])
def test_the_interval_map_is_the_steppers_rk4(rate_hz: float) -> None:
    scenario = paper_scenario()
    car = QuarterCar(scenario.plant, Iso8608Road("C", 20.0, 3.0, 1), SineMass())
    model = PaperPlantModel(car)
    period_s = 1.0 / rate_hz
    substeps = substeps_for(period_s, scenario.maximum_plant_step_s)
    function = interval_map(model, period_s, substeps, compiled=False)
    rng = np.random.default_rng(3)
    for _ in range(5):
        k = int(rng.integers(0, 400))
        t_s = k * period_s
        state = tuple(rng.normal(0.0, [0.02, 0.2, 0.01, 0.5, 3e4]))
        voltage = float(rng.uniform(-10.0, 10.0))
        expected = rk4_hold(car.derivative, t_s, state, voltage, period_s, substeps)
        actual = np.array(function(state, voltage, _stage_inputs(model, t_s, period_s,
                                                                 substeps))).ravel()
        np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-12)


def test_the_interval_map_follows_a_lifted_wheel() -> None:
    """The lift-off saturation (fmin) is in the symbolic map as in the scalar one."""
    car = QuarterCar(paper_scenario().plant, BumpRoad(0.08, 2.0, 20.0, 0.0), ConstantMass(550.0))
    model = PaperPlantModel(car)
    function = interval_map(model, 0.005, 5, compiled=False)
    lifted = (0.0, 0.0, 0.05, 2.0, 0.0)
    assert car.outputs(0.5, lifted).wheel_lifted
    expected = rk4_hold(car.derivative, 0.5, lifted, 1.0, 0.005, 5)
    actual = np.array(function(lifted, 1.0, _stage_inputs(model, 0.5, 0.005, 5))).ravel()
    np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-12)


def test_the_physical_corner_plugs_in() -> None:
    """Any plant with an ops-generic right-hand side: the physical corner's interval map is its
    own RK4 step too (not selectable from scenarios yet)."""
    car = PhysicalQuarterCar(PhysicalParameters(), BumpRoad(0.05, 2.0, 10.0, 0.0),
                             ConstantMass(550.0))
    model = optimisable_plant(car)
    assert isinstance(model, PhysicalPlantModel)
    function = interval_map(model, 0.002, 2, compiled=False)
    rest = list(car.static_state(550.0))
    rest[1] = 0.1
    expected = rk4_hold(car.derivative, 0.08, tuple(rest), 4.0, 0.002, 2)
    actual = np.array(function(rest, 4.0, _stage_inputs(model, 0.08, 0.002, 2))).ravel()
    np.testing.assert_allclose(actual, expected, rtol=1e-10, atol=1e-12)
    ops = casadi_ops()
    x = casadi.SX.sym("x", 7)
    acceleration = model.body_acceleration_m_s2(ops, [x[i] for i in range(7)], (0.0, 0.0, 550.0))
    value = float(casadi.Function("a", [x], [acceleration])(rest))
    assert value == pytest.approx(car.outputs(0.0, rest).body_acceleration_m_s2, rel=1e-12)


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0])
def test_the_filter_states_give_the_kpis_weighting(rate_hz: float) -> None:
    signal = np.random.default_rng(5).normal(0.0, 1.0, 2000)
    signal[:100] += 3.0  # a step, so the high pass acts
    for name, weighting in WEIGHTINGS.items():
        discrete = discrete_weighting(name, 1.0 / rate_hz)
        states = filter_states(discrete, signal)
        _, _, c, d = discrete
        np.testing.assert_allclose(c @ states + d * signal, weighting.apply(signal, rate_hz),
                                   rtol=1e-7, atol=1e-9)


def test_stage_times_are_the_steppers_float_times() -> None:
    times = stage_times(0.37, 0.005, 5)
    assert len(times) == 20
    assert times[0] == 0.37 and times[-1] == 0.37 + 0.001 * 5
    assert times[1] == times[2] == 0.37 + 0.0005


def test_share_of_achievable() -> None:
    assert share_of_achievable(1.0, 0.8, 0.5) == pytest.approx(0.4)
    assert share_of_achievable(1.0, 1.2, 0.5) == pytest.approx(-0.4)
    assert share_of_achievable(1.0, 0.5, 0.5) == 1.0
    assert math.isnan(share_of_achievable(1.0, 0.8, 1.0))  # nothing achievable
    assert math.isnan(share_of_achievable(1.0, math.nan, 0.5))


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="weighting"):
        BoundSettings(weighting="a")
    with pytest.raises(ValueError, match="compile"):
        BoundSettings(compile="maybe")
    assert BoundSettings().rate_weight_s2 == pytest.approx((0.01 / 1000.0) ** 2)


def test_a_broken_compiler_falls_back_to_the_virtual_machine(monkeypatch) -> None:
    """``compile="auto"``: a compiler that fails costs speed, not the bound."""
    broken = dict(problem._JIT_OPTIONS, jit_options={"compiler": "/nonexistent/cc",
                                                      "verbose": False})
    monkeypatch.setattr(problem, "_JIT_OPTIONS", broken)
    monkeypatch.setattr(problem, "_INTERVAL_CACHE", {})
    scenario = dataclasses.replace(paper_scenario(), duration_s=0.05)
    car = QuarterCar(scenario.plant, scenario.road, scenario.mass)
    model = PaperPlantModel(car)
    steps, period_s = 10, 0.005
    states = np.zeros((5, steps + 1))
    states[:, 0] = scenario.initial_state
    for k in range(steps):
        states[:, k + 1] = rk4_hold(car.derivative, k * period_s, tuple(states[:, k]), 0.0,
                                    period_s, 5)
    messages: list[str] = []
    solution = problem.solve_bound(model, scenario.initial_state, period_s, steps, 5, 10.0,
                                   problem.WarmStart("passive", np.zeros(steps), states),
                                   BoundSettings(compile="auto"), messages.append)
    assert any("virtual machine" in m for m in messages)
    assert solution.statistics.success and not solution.statistics.compiled
    with pytest.raises(problem.BoundError, match="compiling"):
        problem.solve_bound(model, scenario.initial_state, period_s, steps, 5, 10.0,
                            problem.WarmStart("passive", np.zeros(steps), states),
                            BoundSettings(compile="yes"))


def test_a_warm_start_outside_the_constraints_is_named() -> None:
    """The fallback to the warm start is only for a warm start the problem allows."""
    from pneusus_hil.bound.run import warm_start_violation

    scenario = paper_scenario()
    model = PaperPlantModel(QuarterCar(scenario.plant, scenario.road, scenario.mass))
    states = np.zeros((5, 4))
    warm = problem.WarmStart("x", np.zeros(3), states)
    inside = {"max_abs_rsd_after_skip": 1.5, "max_abs_rtf": 0.2}
    assert warm_start_violation(model, warm, inside, BoundSettings(), scenario, 0.01) == ""
    assert warm_start_violation(model, warm, inside, BoundSettings(constrain_rsd=True),
                                scenario, 0.01) == "|RSD| <= 1"
    states[0, 2] = 0.1  # 10 cm deflection: beyond z_as0 / 2
    assert warm_start_violation(model, warm, inside, BoundSettings(), scenario,
                                0.01).startswith("suspension_deflection_m")
