"""The pressure guard of every active controller: the band and the collapse floor
(:class:`pneusus_hil.control.base.PressureGuard`)."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from pneusus_hil import native
from pneusus_hil.control.base import Measurement, PressureGuard, keep_pressure_in_band
from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.closed_loop import run_closed_loop
from pneusus_hil.sim.scenario import scenario_from_mapping

RATE_HZ = 500.0
HORIZON_S = ControllerParameters().collapse_horizon_s

# Off every suite: a heavy car fast on ISO 8608 class E, a valve and a k_a the controllers do
# not know (one sample of the Monte Carlo sweep in the README, "Off the suite"). Passive rides
# it out; without the collapse floor proposed_road and LQR vent while the wheel drives the
# bellow in, and the paper plant's air spring collapses.
ROUGH_ROAD = {
    "base": "iso8608-c",
    "duration_s": 8.0,
    "road": {"kind": "iso8608", "road_class": "E", "speed_m_s": 37.104215487499424, "seed": 1},
    "mass": {"kind": "constant", "value_kg": 583.3984876213774},
    "plant": {
        "valve_flow_gain_kg_s_v": 0.0010256476603753167,
        "pneumatic_stiffness_n_m": 3112.040483661216,
    },
}


@pytest.fixture
def ran_from_source(request: pytest.FixtureRequest) -> bool:
    """True when this test has run, and passed, in a pytest of its own from source: compiled,
    NominalModel is a native class, which cannot be monkeypatched. From source, False: the test
    patches and runs here."""
    if native.status() != "compiled":
        return False
    environment = {**os.environ, native.PURE_PYTHON_VARIABLE: "1"}
    completed = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
         request.node.nodeid], capture_output=True, text=True, env=environment,
        cwd=native.ROOT, timeout=600, check=False)
    assert completed.returncode == 0, completed.stdout[-4000:] + completed.stderr[-2000:]
    assert "1 passed" in completed.stdout, completed.stdout[-2000:]
    return True


def _measurement(height_m: float, rate_m_s: float, pressure_pa: float) -> Measurement:
    """The body height_m above a wheel at 0 (negative: the bellow compressed by that much),
    the body moving at rate_m_s (negative: compressing), the pressure deviation pressure_pa."""
    return Measurement(
        body_height_m=height_m, body_velocity_m_s=rate_m_s, wheel_height_m=0.0,
        wheel_velocity_m_s=0.0, bellow_pressure_pa=pressure_pa,
    )


def test_at_the_floor_the_compressed_suspension_has_no_stiffness_left() -> None:
    model = NominalModel()
    gamma, area = model.polytropic_index, model.bellow_area_m2
    for x1, rate in ((0.0, 0.0), (-0.05, -0.5), (-0.08, -1.2), (0.02, 0.3)):
        floor = model.collapse_floor_pa(x1, rate, 0.0, 0.0, HORIZON_S)
        height = model.bellow_height_m(x1, 0.0)
        compressed = height + min(rate, 0.0) * HORIZON_S
        # P h^gamma is constant under compression: the pressure at the compressed height.
        pressure = floor * (height / compressed) ** gamma
        stiffness = model.suspension_stiffness_n_m + gamma * pressure * area / compressed
        assert stiffness == pytest.approx(0.0, abs=1e-6 * model.suspension_stiffness_n_m)


def test_the_guard_is_idle_at_rest_and_blocks_venting_in_a_fast_deep_compression() -> None:
    parameters = ControllerParameters()
    guard = PressureGuard(
        parameters.nominal, parameters.collapse_horizon_s, parameters.saturation_bound_v
    )
    low, high = parameters.nominal.pressure_band_pa()
    # At rest the floor lies below the +-350 kPa band: the band is the only limit.
    assert parameters.nominal.collapse_floor_pa(0.0, 0.0, 0.0, 0.0, HORIZON_S) < low
    assert guard.apply(-10.0, _measurement(0.0, 0.0, low + 1.0)) == -10.0
    assert guard.apply(-10.0, _measurement(0.0, 0.0, low)) == 0.0
    assert guard.apply(10.0, _measurement(0.0, 0.0, high)) == 0.0
    # 8 cm in and compressing at 1.2 m/s: -100 kPa is past the floor, venting stops ...
    deep = _measurement(-0.08, -1.2, -100e3)
    assert parameters.nominal.collapse_floor_pa(-0.08, -1.2, 0.0, 0.0, HORIZON_S) > -100e3
    assert guard.apply(-10.0, deep) >= 0.0
    assert guard.apply(4.0, deep) == 4.0  # ... filling is never held back
    # ... while at the same height and pressure without compression it may go on.
    assert guard.apply(-10.0, _measurement(-0.08, 0.0, -100e3)) == -10.0
    # 13 cm in at -200 kPa the design model's suspension has lost its stiffness already:
    # the valve fills at the bound whatever the law asks.
    collapsing = _measurement(-0.13, -0.5, -200e3)
    assert parameters.nominal.collapse_floor_pa(-0.13, -0.5, 0.0, 0.0, 0.0) > -200e3
    for asked in (-10.0, 0.0, 3.0):
        assert guard.apply(asked, collapsing) == parameters.saturation_bound_v


def test_without_the_floor_the_guard_is_the_band(monkeypatch: pytest.MonkeyPatch,
                                                 ran_from_source: bool) -> None:
    if ran_from_source:
        return
    monkeypatch.setattr(NominalModel, "collapse_floor_pa", lambda *arguments: -math.inf)
    parameters = ControllerParameters()
    guard = PressureGuard(
        parameters.nominal, parameters.collapse_horizon_s, parameters.saturation_bound_v
    )
    low, high = parameters.nominal.pressure_band_pa()
    generator = np.random.default_rng(8)
    for voltage, pressure in generator.uniform((-12.0, -5e5), (12.0, 5e5), (2000, 2)):
        expected = keep_pressure_in_band(voltage, pressure, low, high)
        assert guard.apply(voltage, _measurement(0.0, 0.0, pressure)) == expected
    for pressure in (low, high, 0.0):
        for voltage in (-1.0, 0.0, 1.0):
            expected = keep_pressure_in_band(voltage, pressure, low, high)
            assert guard.apply(voltage, _measurement(0.0, 0.0, pressure)) == expected


def _diverges(controller: str, road: dict | None = None) -> bool:
    scenario = scenario_from_mapping(dict(road or ROUGH_ROAD), None, "rough-road")
    made = make_controller(controller, scenario.controller, RATE_HZ)
    return run_closed_loop(scenario, made, RATE_HZ).divergence_time_s is not None


def test_passive_rides_out_the_rough_road() -> None:
    assert not _diverges("passive")


@pytest.mark.parametrize("controller", ["proposed_road", "lqr"])
def test_the_collapse_floor_keeps_the_corner_from_collapsing(
    controller: str, monkeypatch: pytest.MonkeyPatch, ran_from_source: bool
) -> None:
    if ran_from_source:
        return
    assert not _diverges(controller)
    # The band alone (the guard before the collapse floor): the air spring collapses.
    monkeypatch.setattr(NominalModel, "collapse_floor_pa", lambda *arguments: -math.inf)
    assert _diverges(controller)


def test_the_floor_is_defined_for_any_state() -> None:
    """Out-of-range states (the daemon's range checks stop them earlier) give a number or NaN,
    never an exception: the powers are of a ratio of at most 1."""
    model = NominalModel()
    for state in ((1e200, 0.0, 0.0, 0.0), (0.0, -1e300, 0.0, 0.0), (-1e300, 0.0, 0.0, 0.0),
                  (0.0, -math.inf, 0.0, 0.0), (0.0, 0.0, 1e300, -1e300)):
        assert model.collapse_floor_pa(*state, HORIZON_S) < 0.0
    assert math.isnan(model.collapse_floor_pa(math.nan, 0.0, 0.0, 0.0, HORIZON_S))


def test_where_the_suspension_has_collapsed_already_only_filling_saves_it(
    monkeypatch: pytest.MonkeyPatch, ran_from_source: bool
) -> None:
    """The roughest sample of the sweep: LQR vents to -164 kPa at 11 cm of bellow between two
    compressions; the look-ahead floor shuts the valve, and the next compression collapses the
    corner unless the guard fills."""
    roughest = {**ROUGH_ROAD,
                "road": {**ROUGH_ROAD["road"], "speed_m_s": 37.9742304314687},
                "mass": {"kind": "constant", "value_kg": 754.8072882950734},
                "plant": {"valve_flow_gain_kg_s_v": 0.0017214441627443644,
                          "pneumatic_stiffness_n_m": 3749.797600850373}}
    if ran_from_source:
        return
    assert not _diverges("passive", roughest)
    assert not _diverges("lqr", roughest)
    floor = NominalModel.collapse_floor_pa

    def look_ahead_only(model: NominalModel, x1: float, x2: float, x3: float, x4: float,
                        horizon_s: float) -> float:
        # The present height's floor (no look-ahead) is the recovery's: never passed.
        return floor(model, x1, x2, x3, x4, horizon_s) if horizon_s > 0.0 else -math.inf

    monkeypatch.setattr(NominalModel, "collapse_floor_pa", look_ahead_only)
    assert _diverges("lqr", roughest)


@pytest.mark.parametrize(("controller", "recovers"), [
    ("proposed_road", True), ("lqr", True), ("skyhook", True),
    ("proposed", False), ("cfc", False), ("backstepping", False), ("ppf", False),
])
def test_only_the_road_ready_controllers_recover(controller: str, recovers: bool) -> None:
    """The paper's laws hold x_d = 0 through deep compressions the recovery would fill in."""
    parameters = ControllerParameters()
    guard = make_controller(controller, parameters, RATE_HZ).pressure_guard
    assert guard.horizon_s == HORIZON_S
    assert guard.recovery_v == (parameters.saturation_bound_v if recovers else None)


def test_the_horizon_is_configured_and_validated() -> None:
    assert ControllerParameters.from_table({"collapse_horizon_s": 0.1}).collapse_horizon_s == 0.1
    with pytest.raises(ConfigError, match="collapse_horizon_s"):
        ControllerParameters.from_table({"collapse_horizon_s": -0.01})
