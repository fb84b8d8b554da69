"""The ride-height balance of the road-ready controllers (``[controller]
deflection_balance_*``, :mod:`pneusus_hil.control.balance`): with the mean suspension deflection
beyond the start, the command that would move it further off is scaled down; the light-load
physical corner whose valve vents far less than it fills no longer pumps its bellow up."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pneusus_hil.analysis.kpi import compute_kpis
from pneusus_hil.control.balance import DeflectionBalance
from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.comparison import kpi_settings_for
from pneusus_hil.sim.scenario import scenario_from_mapping

PERIOD_S = 0.002
START_M, WIDTH_M = 0.01, 0.01
FULL_PA = 5e4  # a bellow above its static pressure (Pa, deviation)


def _settled(deflection_m: float) -> DeflectionBalance:
    balance = DeflectionBalance(1.0, START_M, WIDTH_M, PERIOD_S)
    balance.reset(deflection_m)
    return balance


def test_a_corner_at_its_height_on_average_is_never_touched() -> None:
    balance = DeflectionBalance(1.0, START_M, WIDTH_M, PERIOD_S)
    rng = np.random.default_rng(3)
    for deflection_m in rng.uniform(-0.05, 0.05, 5000):  # fast travel, zero mean
        voltage_v = float(rng.uniform(-10.0, 10.0))
        assert balance.apply(voltage_v, float(deflection_m), FULL_PA) == voltage_v
    assert abs(balance.mean_deflection_m) < START_M


def test_riding_high_stops_filling_and_riding_low_stops_venting() -> None:
    high = _settled(START_M + 2 * WIDTH_M)
    assert high.apply(6.0, START_M + 2 * WIDTH_M, FULL_PA) == 0.0
    assert high.apply(-6.0, START_M + 2 * WIDTH_M, FULL_PA) == -6.0  # venting back: kept
    low = _settled(-START_M - 2 * WIDTH_M)
    assert low.apply(-6.0, -START_M - 2 * WIDTH_M, -FULL_PA) == 0.0
    assert low.apply(-6.0, -START_M - 2 * WIDTH_M, FULL_PA) == 0.0  # at any pressure
    assert low.apply(6.0, -START_M - 2 * WIDTH_M, FULL_PA) == 6.0
    half = _settled(START_M + WIDTH_M / 2)
    assert half.apply(8.0, START_M + WIDTH_M / 2, FULL_PA) == pytest.approx(4.0)
    assert _settled(START_M).apply(8.0, START_M, FULL_PA) == 8.0  # from the start on


def test_a_corner_riding_high_below_its_static_pressure_may_fill() -> None:
    """Riding high with the bellow below static pressure is the road's doing, not a pumped-up
    bellow: holding its fills back deepened the next compression (the paper plant collapsed on
    class E samples), so they pass."""
    high = _settled(START_M + 2 * WIDTH_M)
    for pressure_pa in (0.0, -FULL_PA, math.nan):
        assert high.apply(6.0, START_M + 2 * WIDTH_M, pressure_pa) == 6.0


def test_the_mean_is_the_exact_first_order_step_and_ignores_bad_samples() -> None:
    balance = DeflectionBalance(0.5, START_M, WIDTH_M, PERIOD_S)
    for _ in range(250):  # 0.5 s of a held 2 cm
        balance.apply(0.0, 0.02)
    assert balance.mean_deflection_m == pytest.approx(0.02 * (1.0 - math.exp(-1.0)), rel=1e-12)
    kept = balance.mean_deflection_m
    for bad in (math.nan, math.inf):
        balance.apply(1.0, bad)
        assert balance.mean_deflection_m == kept
    balance.reset(math.nan)
    assert balance.mean_deflection_m == 0.0


def test_time_constant_zero_is_off_and_the_settings_are_validated() -> None:
    for off in (DeflectionBalance(0.0, 0.0, WIDTH_M, PERIOD_S), DeflectionBalance.off(PERIOD_S)):
        assert not off.enabled
        assert off.apply(10.0, 1.0, FULL_PA) == 10.0
    for arguments in ((-1.0, START_M, WIDTH_M, PERIOD_S), (1.0, -0.1, WIDTH_M, PERIOD_S),
                      (1.0, START_M, 0.0, PERIOD_S), (1.0, START_M, WIDTH_M, 0.0)):
        with pytest.raises(ValueError, match="deflection balance"):
            DeflectionBalance(*arguments)
    defaults = ControllerParameters()
    assert (defaults.deflection_balance_time_constant_s, defaults.deflection_balance_start_m,
            defaults.deflection_balance_width_m) == (1.0, 0.01, 0.01)
    for field, value in (("deflection_balance_time_constant_s", -1.0),
                         ("deflection_balance_start_m", 2.0),
                         ("deflection_balance_width_m", 0.0)):
        with pytest.raises(ConfigError, match=field):
            ControllerParameters.from_table({field: value})


@pytest.mark.parametrize(("controller", "balanced"), [
    ("proposed_road", True), ("skyhook", True), ("lqr", True),
    ("proposed", False), ("cfc", False), ("passive", False)])
def test_only_the_road_ready_controllers_balance(controller: str, balanced: bool) -> None:
    """A body held 4 cm extended for 3 s with its bellow above static pressure: the
    road-ready laws stop filling, the paper's do not change (the same commands with the
    balance off)."""
    measurements = [Measurement(0.04, 0.0, 0.0, 0.0, 2e4, 550.0)] * 1500
    commands = []
    for time_constant_s in (0.0, 1.0):
        parameters = ControllerParameters(deflection_balance_time_constant_s=time_constant_s)
        made = make_controller(controller, parameters, 1.0 / PERIOD_S)
        commands.append([made.step(k * PERIOD_S, m).valve_voltage_v
                         for k, m in enumerate(measurements)])
    assert (commands[0] != commands[1]) == balanced
    if balanced:
        assert max(commands[1][-250:]) <= 0.0  # riding 4 cm high: no filling any more


def test_a_raised_ride_height_moves_the_band_with_it() -> None:
    """desired_height_m = 3 cm: a corner riding 3 cm extended is at its height (nothing is
    scaled), one at the design height rides 3 cm low (venting is scaled, filling is not)."""
    raised = DeflectionBalance(1.0, START_M, WIDTH_M, PERIOD_S, target_m=0.03)
    assert raised.mean_deflection_m == 0.03  # a plain start is at the target
    for _ in range(2000):
        assert raised.apply(7.0, 0.03, FULL_PA) == 7.0
        assert raised.apply(-7.0, 0.03, FULL_PA) == -7.0
    raised.reset(0.0)
    assert raised.apply(-7.0, 0.0) == 0.0 and raised.apply(7.0, 0.0, FULL_PA) == 7.0
    parameters = ControllerParameters(desired_height_m=0.03)
    measurements = [Measurement(0.03, 0.0, 0.0, 0.0, 2e4, 550.0)] * 1500
    for controller in ("proposed_road", "skyhook", "lqr"):
        commands = []
        for time_constant_s in (0.0, 1.0):
            made = make_controller(controller, dataclasses.replace(
                parameters, deflection_balance_time_constant_s=time_constant_s), 500.0)
            commands.append([made.step(k * PERIOD_S, m).valve_voltage_v
                             for k, m in enumerate(measurements)])
        assert commands[0] == commands[1], controller


LIGHT_CORNER = {
    "base": "iso8608-c", "duration_s": 8.0,
    "road": {"kind": "iso8608", "road_class": "D", "speed_m_s": 30.0, "seed": 2},
    "mass": {"kind": "constant", "value_kg": 420.0}, "plant": {"model": "physical"},
}


def _ride(controller: str, time_constant_s: float) -> tuple[float, float]:
    """Wk RMS (m/s^2) and mean suspension deflection (m) on the light physical corner."""
    scenario = scenario_from_mapping(dict(LIGHT_CORNER), None, "light-corner")
    parameters = dataclasses.replace(
        scenario.controller, deflection_balance_time_constant_s=time_constant_s)
    run = run_closed_loop(scenario, make_controller(controller, parameters, 500.0), 500.0)
    kpis = compute_kpis(run.series, kpi_settings_for(scenario), run.divergence_time_s)
    deflection = np.asarray(run.series["body_height_m"]) - np.asarray(run.series["wheel_height_m"])
    return kpis["rms_acceleration_iso_wk_m_s2"], float(np.mean(deflection))


@pytest.mark.slow
def test_the_light_corner_no_longer_rides_high_and_worse_than_passive() -> None:
    """Physical corner, 420 kg (its exhaust passes about 12 % of the flow the law assumes),
    ISO D at 30 m/s: without the balance proposed_road pumps the bellow up, rides 15 mm higher
    than passive and 11 % worse (measured +10.8 %); with it, no worse than passive."""
    passive_wk, passive_deflection = _ride("passive", 1.0)
    off_wk, off_deflection = _ride("proposed_road", 0.0)
    on_wk, on_deflection = _ride("proposed_road", 1.0)
    assert off_wk > 1.08 * passive_wk and off_deflection > passive_deflection + 0.01
    assert on_wk < passive_wk and on_deflection < off_deflection - 0.005
