"""Every registered controller honours the Controller protocol and its configuration tables."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.proposed_road import road_ready_parameters
from pneusus_hil.control.reference import RoadFollowingReference
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.errors import ConfigError

MEASUREMENT = Measurement(0.01, 0.02, 0.003, -0.1, 2.0e4, 550.0)
FUNNEL_CONTROLLERS = ("ppf", "proposed", "proposed_paper_literal", "proposed_road")


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_signal_names_and_funnel_counts_are_part_of_every_controller(name: str) -> None:
    controller = make_controller(name, ControllerParameters(), 500.0)
    controller.reset()
    assert controller.funnel_touches == 0 and controller.funnel_replans == 0
    output = controller.step(0.0, MEASUREMENT)
    assert set(output.signals) == set(controller.signal_names)
    assert "tracking_error_m" in output.signals
    assert "reference_height_m" in output.signals
    # proposed_road's reference starts on the body (reference "start"), the others' is 0.
    expected_reference_m = MEASUREMENT.body_height_m if name == "proposed_road" else 0.0
    assert output.signals["reference_height_m"] == pytest.approx(expected_reference_m)
    assert isinstance(controller.funnel_touches, int)
    assert isinstance(controller.funnel_replans, int)
    assert ("funnel_replans" in controller.signal_names) == (name in FUNNEL_CONTROLLERS)


@pytest.mark.parametrize("name", FUNNEL_CONTROLLERS)
def test_funnel_controllers_count_replans_and_reset_them(name: str) -> None:
    """e1 = 5 cm at t = 3 s is far outside the designed funnel: paper touches, others re-plan."""
    controller = make_controller(name, ControllerParameters(), 500.0)
    controller.step(0.0, MEASUREMENT)
    output = controller.step(3.0, Measurement(0.05, 0.0, 0.0, 0.0, 0.0, 550.0))
    if name == "proposed_paper_literal":
        assert controller.funnel_touches == 1 and controller.funnel_replans == 0
    else:
        assert controller.funnel_replans == 1 and controller.funnel_touches == 0
        assert output.signals["funnel_replans"] == 1.0
        error_m = output.signals["tracking_error_m"]
        assert output.signals["funnel_lower_m"] < error_m < output.signals["funnel_upper_m"]
    controller.reset()
    assert controller.funnel_touches == 0 and controller.funnel_replans == 0


def test_the_paper_funnel_mode_is_selectable_per_controller() -> None:
    parameters = ControllerParameters.from_table({"funnel": {"mode": "paper"}})
    controller = make_controller("ppf", parameters, 500.0)
    controller.step(0.0, MEASUREMENT)
    controller.step(3.0, Measurement(0.05, 0.0, 0.0, 0.0, 0.0, 550.0))
    assert controller.funnel_touches == 1 and controller.funnel_replans == 0


def test_the_new_tables_are_validated_and_reach_the_parameters() -> None:
    parameters = ControllerParameters.from_table({
        "reference": {"kind": "road_following", "cutoff_hz": 0.8, "damping": 0.9},
        "funnel": {"trigger_fraction": 0.95, "restart_fraction": 0.8, "maximum_rho_0_m": 0.05,
                   "saturation_time_s": 0.3},
        "proposed_road": {"k1": 4.0, "rho_inf_m": 0.02, "pressure_floor_pa": -1.5e5,
                          "reference": {"high_cutoff_hz": 1.5}},
    })
    assert parameters.reference.cutoff_hz == 0.8 and parameters.reference.damping == 0.9
    assert parameters.funnel.maximum_rho_0_m == 0.05 and parameters.funnel.restart_fraction == 0.8
    road = road_ready_parameters(parameters)
    assert (road.k1, road.k2, road.k3) == (4.0, 15.0, 3.0)
    assert road.performance.rho_inf_m == 0.02 and road.performance.rho_0_m == 0.058
    assert road.reference.kind == "road_following" and road.reference.high_cutoff_hz == 1.5
    assert road.nominal.pressure_band_pa() == (-1.5e5, 3.5e5)
    for bad in (
        {"reference": {"kind": "ramp"}},
        {"reference": {"cutoff_hz": -1.0}},
        {"funnel": {"mode": "breaking"}},
        {"funnel": {"restart_fraction": 0.98}},  # above the trigger
        {"funnel": {"unknown": 1}},
        {"proposed_road": {"k1": 0.0}},
        {"proposed_road": {"pressure_floor_pa": 1.0e4}},  # above the static pressure
        {"proposed_road": {"velocity_error_rate": "fast"}},
        {"proposed_road": {"reference": {"demand_full_fraction": 2.0}}},
    ):
        with pytest.raises(ConfigError):
            ControllerParameters.from_table(bad, source="scenario.toml")


def test_proposed_road_takes_the_velocity_errors_rate_from_the_model_unless_told_filter() -> None:
    """``velocity_error_rate``: ``model`` (default) forms the rate of alpha2's -k2 e2 from the
    design model, ``filter`` differentiates the measured velocity as the paper does. A body
    velocity that jumps (as an estimate's error does) reaches the command through the filter's
    derivative only with ``filter``; with ``model`` through k2 e2 and z2 alone."""
    filtered = ControllerParameters.from_table({"proposed_road": {"velocity_error_rate": "filter"}})
    assert filtered.proposed_road.velocity_error_rate == "filter"
    assert ControllerParameters().proposed_road.velocity_error_rate == "model"
    with pytest.raises(ValueError, match="velocity_error_rate"):
        dataclasses.replace(ControllerParameters().proposed_road, velocity_error_rate="fast")
    kicks = {}
    for name, parameters in (("model", ControllerParameters()), ("filter", filtered)):
        controller = make_controller("proposed_road", parameters, 500.0)
        for k in range(50):
            controller.step(k / 500.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
        still = controller.step(50 / 500.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
        kicked = make_controller("proposed_road", parameters, 500.0)
        for k in range(50):
            kicked.step(k / 500.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
        jump = kicked.step(50 / 500.0, Measurement(0.0, 0.001, 0.0, 0.0, 0.0, 550.0))
        kicks[name] = abs(jump.signals["unsaturated_voltage_v"]
                          - still.signals["unsaturated_voltage_v"])
    # 1 mm/s in one period: the filter's derivative makes it a rate of 0.5 m/s^2, times k2
    # and N(zeta): 11.2 V of unsaturated command; the model's rate does not see it: 0.80 V.
    assert kicks["model"] < 0.2 * kicks["filter"]


def test_proposed_road_follows_the_wheel_and_keeps_the_paper_controller_unchanged() -> None:
    road = make_controller("proposed_road", ControllerParameters(), 500.0)
    paper = make_controller("proposed", ControllerParameters(), 500.0)
    assert isinstance(road.reference, RoadFollowingReference)  # type: ignore[attr-defined]
    assert road.parameters.k1 == 3.0 and paper.parameters.k1 == 35.0  # type: ignore[attr-defined]
    wheel_up = Measurement(0.0, 0.0, 0.02, 0.0, 0.0, 550.0)
    first = road.step(0.0, wheel_up)
    assert first.signals["reference_height_m"] == pytest.approx(0.0)  # starts on the body
    for k in range(1, 2000):  # 4 s: the reference has come to the wheel
        later = road.step(k / 500.0, wheel_up)
    assert later.signals["reference_height_m"] == pytest.approx(0.02, abs=1e-4)
    assert paper.step(0.0, Measurement(0.0, 0.0, 0.02, 0.0, 0.0, 550.0)).signals[
        "reference_height_m"] == 0.0


def test_a_scheduled_reference_raises_its_cutoff_with_the_valve_demand() -> None:
    reference = RoadFollowingReference(0.5, 1.0, 2e-3, high_cutoff_hz=1.2,
                                       demand_time_constant_s=0.5, demand_full_fraction=0.5)
    reference.step(0.0, 0.0, 0.0)
    assert reference.cutoff_hz == 0.5
    for index in range(1, 2000):  # 4 s always saturated: demand -> 1
        reference.observe_command(True)
        reference.step(index * 2e-3, 0.0, 0.0)
    assert reference.demand > 0.99 and reference.cutoff_hz == pytest.approx(1.2)
    for index in range(2000, 2250):  # 0.5 s idle: demand about 0.37, cut-off in between
        reference.observe_command(False)
        reference.step(index * 2e-3, 0.0, 0.0)
    assert 0.5 < reference.cutoff_hz < 1.2
    assert math.isclose(reference.demand, math.exp(-1.0), rel_tol=0.02)
    reference.reset()
    assert reference.demand == 0.0 and reference.cutoff_hz == 0.5


def test_the_pressure_band_only_stops_commands_that_push_further_out() -> None:
    from pneusus_hil.control.base import keep_pressure_in_band

    assert keep_pressure_in_band(-5.0, -4.0e5, -3.5e5, 3.5e5) == 0.0  # no venting below
    assert keep_pressure_in_band(+5.0, -4.0e5, -3.5e5, 3.5e5) == 5.0  # filling back is allowed
    assert keep_pressure_in_band(+5.0, +4.0e5, -3.5e5, 3.5e5) == 0.0  # no filling above it
    assert keep_pressure_in_band(-5.0, +4.0e5, -3.5e5, 3.5e5) == -5.0
    assert keep_pressure_in_band(-5.0, 1.0e5, -3.5e5, 3.5e5) == -5.0  # inside: untouched
    assert keep_pressure_in_band(-5.0, -2.5e5, -2.04e5, 3.5e5) == 0.0  # an asymmetric band
    assert keep_pressure_in_band(-5.0, -2.0e5, -2.04e5, 3.5e5) == -5.0
    assert keep_pressure_in_band(-5.0, -2.04e5, -2.04e5, 3.5e5) == 0.0  # at the edge: a
    # saturated reading says only that the pressure is at least that far out


def test_the_band_is_symmetric_but_for_proposed_road_whose_floor_is_the_sensor_range() -> None:
    """Every controller drives the deviation within +-bellow_pressure_limit_pa; proposed_road
    vents no lower than the bottom of SensorBellowPressure's DBC range (its pressure_floor_pa
    default), where the daemon reads a saturated pressure and its range guard closes the
    valve anyway; a floor below -limit does not widen the band."""
    from pneusus_hil.can.codec import Codec
    from pneusus_hil.can.frames import SensorFrame
    from pneusus_hil.control.parameters import NominalModel
    from pneusus_hil.control.proposed_road import road_ready_parameters

    # The reference starts on the wheel, so the body 2 cm above it is an error from the start.
    parameters = ControllerParameters.from_table(
        {"proposed_road": {"reference": {"start": "wheel"}}})
    limit_pa = parameters.nominal.bellow_pressure_limit_pa
    assert parameters.nominal.pressure_band_pa() == (-limit_pa, limit_pa)
    low_pa, _ = Codec.from_dbc().limits(SensorFrame, "bellow_pressure_pa")
    assert parameters.proposed_road.pressure_floor_pa == low_pa
    assert road_ready_parameters(parameters).nominal.pressure_band_pa() == (low_pa, limit_pa)
    wide = dataclasses.replace(NominalModel(), bellow_pressure_floor_pa=-1e6)
    assert wide.pressure_band_pa() == (-limit_pa, limit_pa)
    # The body 2 cm high and rising: proposed_road wants to vent, just below the floor.
    measurement = Measurement(0.02, 0.3, 0.0, 0.0, low_pa - 6.0e3, 550.0)
    road = parameters.proposed_road
    deeper = dataclasses.replace(parameters, proposed_road=dataclasses.replace(
        road, pressure_floor_pa=-limit_pa))
    for floor_parameters, vents in ((parameters, False), (deeper, True)):
        controller = make_controller("proposed_road", floor_parameters, 500.0)
        for index in range(5):
            voltage_v = controller.step(index * 2e-3, measurement).valve_voltage_v
        assert (voltage_v < 0.0) is vents


@pytest.mark.parametrize("name", [name for name in CONTROLLER_NAMES if name != "passive"])
def test_no_active_controller_vents_below_the_pressure_band_or_fills_above_it(name: str) -> None:
    """The band is for every active controller. Sky-hook and LQR once lacked it: their
    volume-change feed-forward vents a bellow that is compressed fast whatever its pressure
    (about one in ten of these samples did), and on the paper plant a class E road let it
    collapse."""
    limit_pa = ControllerParameters().nominal.bellow_pressure_limit_pa
    generator = random.Random(1)
    for _ in range(300):
        pressure_pa = generator.choice((-1.0, 1.0)) * generator.uniform(1.02, 2.3) * limit_pa
        measurement = Measurement(
            generator.uniform(-0.05, 0.05), generator.uniform(-1.0, 1.0),
            generator.uniform(-0.05, 0.05), generator.uniform(-2.0, 2.0), pressure_pa, 550.0,
        )
        controller = make_controller(name, ControllerParameters(), 500.0)
        voltage_v = controller.step(0.0, measurement).valve_voltage_v
        pushes_out = voltage_v < 0.0 if pressure_pa < 0.0 else voltage_v > 0.0
        assert not pushes_out, (name, measurement, voltage_v)
