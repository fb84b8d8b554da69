"""Where the road-following reference starts (:mod:`pneusus_hil.control.reference`, "Start"):
on the wheel at rest, or on the body's height and velocity, whose offset from the wheel then
decays as the free response of a second-order filter at ``start_cutoff_hz``."""

from __future__ import annotations

import math

import pytest

from pneusus_hil.control.base import Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import ReferenceSettings, RoadFollowingReference
from pneusus_hil.control.registry import make_controller
from tests.control.scenario_errors import assert_bad_scenario_names

PERIOD_S = 2e-3
SCHEDULE = {"high_cutoff_hz": 1.2, "demand_time_constant_s": 3.0, "demand_full_fraction": 0.5}


def _reference(start_on_body: bool, prefilter_hz: float = 4.0, offset_m: float = 0.0,
               start_cutoff_hz: float = 1.2) -> RoadFollowingReference:
    return RoadFollowingReference(0.5, 1.0, PERIOD_S, offset_m, **SCHEDULE,
                                  prefilter_cutoff_hz=prefilter_hz, start_on_body=start_on_body,
                                  start_cutoff_hz=start_cutoff_hz)


def _road(t_s: float) -> float:
    return 0.02 * math.sin(2.0 * math.pi * 0.7 * t_s) + 0.004 * math.sin(2.0 * math.pi * 9 * t_s)


def _ride(reference: RoadFollowingReference, seconds: float, body=(0.03, -0.25), road=_road):
    """Samples over ``road`` with the body (m, m/s) passed on every step, an idle valve."""
    rows = []
    for k in range(round(seconds / PERIOD_S)):
        t_s = k * PERIOD_S
        rows.append(reference.step(t_s, road(t_s), 0.0, *body))
        reference.observe_command(False)
    return rows


@pytest.mark.parametrize("prefilter_hz", [0.0, 4.0])
def test_a_wheel_start_ignores_the_body_float_for_float(prefilter_hz: float) -> None:
    with_body = _ride(_reference(False, prefilter_hz), 2.0)
    without = []
    reference = _reference(False, prefilter_hz)
    for k in range(round(2.0 / PERIOD_S)):
        without.append(reference.step(k * PERIOD_S, _road(k * PERIOD_S), 0.0))
        reference.observe_command(False)
    assert with_body == without


@pytest.mark.parametrize("prefilter_hz", [0.0, 4.0])
@pytest.mark.parametrize("start_cutoff_hz", [0.5, 1.2, 3.0])
def test_a_body_start_adds_the_free_response_of_the_offset(
        prefilter_hz: float, start_cutoff_hz: float) -> None:
    """x_d = the wheel start's x_d + (o0 + (o0' + w o0) t) exp(-w t) (critical damping), with
    its exact rates; the first sample is the body itself."""
    height_m, velocity_m_s, offset_m = 0.03, -0.25, 0.005
    wheel = _ride(_reference(False, prefilter_hz, offset_m), 3.0)
    body = _ride(_reference(True, prefilter_hz, offset_m, start_cutoff_hz), 3.0,
                 (height_m, velocity_m_s))
    assert body[0].height_m == pytest.approx(height_m, abs=1e-15)
    assert body[0].velocity_m_s == pytest.approx(velocity_m_s, abs=1e-15)
    w = 2.0 * math.pi * start_cutoff_hz
    o0, r0 = height_m - offset_m - _road(0.0), velocity_m_s
    for k in (0, 1, 7, 100, 250):
        t = k * PERIOD_S
        decay = math.exp(-w * t)
        o = (o0 + (r0 + w * o0) * t) * decay
        rate = (r0 - w * (r0 + w * o0) * t) * decay
        acceleration = -w * w * o - 2.0 * w * rate
        jerk = -w * w * rate - 2.0 * w * acceleration
        expected = (o, rate, acceleration, jerk)
        for got, plain, want in zip(body[k], wheel[k], expected, strict=True):
            assert got - plain == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_the_offset_is_dropped_once_negligible_and_the_reference_is_the_wheel_start() -> None:
    wheel = _ride(_reference(False), 8.0)
    body = _ride(_reference(True, start_cutoff_hz=3.0), 8.0)
    assert body[-1] == wheel[-1]
    assert body[0] != wheel[0]


def test_a_warm_start_starts_on_the_body_again_and_a_non_finite_body_on_the_wheel() -> None:
    reference = _reference(True)
    _ride(reference, 1.0)
    reference.warm_reset()
    assert reference.step(0.0, 0.01, 0.0, -0.02, 0.1)[:2] == pytest.approx((-0.02, 0.1))
    reference.reset()
    assert reference.step(0.0, 0.01, 0.0, math.nan, 0.1)[:2] == (0.01, 0.0)
    reference.reset()
    assert reference.step(0.0, 0.01, 0.0, -0.02, math.inf)[:2] == pytest.approx((-0.02, 0.0))


def test_a_controller_with_a_body_start_begins_with_zero_tracking_error() -> None:
    """The paper scenario's start, 5 cm above the wheel and moving: e1 = 0 on the first step
    with ``start = "body"``, 5 cm with the wheel start."""
    measurement = Measurement(0.05, 0.2, 0.0, 0.0, 0.0)
    for start, e1_m in (("body", 0.0), ("wheel", 0.05)):
        parameters = ControllerParameters.from_table(
            {"proposed_road": {"reference": {"start": start}}})
        controller = make_controller("proposed_road", parameters, 500.0)
        output = controller.step(0.0, measurement)
        assert output.signals["tracking_error_m"] == pytest.approx(e1_m, abs=1e-12)


def test_the_settings_are_checked_and_read() -> None:
    with pytest.raises(ValueError):
        ReferenceSettings(start="roof")
    with pytest.raises(ValueError):
        ReferenceSettings(start_cutoff_hz=0.0)
    parameters = ControllerParameters.from_table({"reference": {
        "kind": "road_following", "start": "body", "start_cutoff_hz": 2.0}})
    assert (parameters.reference.start, parameters.reference.start_cutoff_hz) == ("body", 2.0)


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[controller.proposed_road.reference]\nstart = 'roof'\n",
         "controller.proposed_road.reference.start = 'roof': allowed: wheel, body"),
        ("[controller.reference]\nstart_cutoff_hz = 0.0\n",
         "controller.reference.start_cutoff_hz = 0.0: allowed: >= 0.001 and <= 50"),
    ],
)
def test_a_bad_start_names_file_field_value_and_range(tmp_path, content: str,
                                                      expected: str) -> None:
    assert_bad_scenario_names(tmp_path, content, expected)


def test_the_start_offset_is_no_lag_of_the_travel_demand() -> None:
    """A body starting 4 cm off a flat road: the travel demand (1 / 2 cm) does not take the
    start for a road level the reference lags behind, so the cut-off stays at its low end."""
    reference = RoadFollowingReference(
        0.5, 1.0, PERIOD_S, 0.0, **SCHEDULE, prefilter_cutoff_hz=4.0, start_on_body=True,
        travel_demand_start_m=0.01, travel_demand_full_m=0.02)
    rows = _ride(reference, 3.0, (0.04, 0.0), road=lambda t_s: 0.0)
    assert rows[0].height_m == pytest.approx(0.04)
    assert abs(reference.mean_lag_m) < 1e-12
    assert reference.cutoff_hz == 0.5
