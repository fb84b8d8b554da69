"""Beyond the widest funnel a road-following reference moves instead of the funnel breaking.

On the physical corner a 12 cm x 3 m bump at 8 m/s lifts the body 10 cm above the
road-following reference, more than the widest re-planned funnel (10 cm) holds; the daemon's
funnel supervision then went SAFE with an intact controller (tests/faults/
test_beyond_widest_funnel_daemon.py). ``[controller.funnel] beyond_widest = "move_reference"``
shifts the reference instead (pneusus_hil/control/funnel.py, reference/road_following.py).
"""

from __future__ import annotations

import dataclasses

import pytest

from pneusus_hil.control.base import Measurement
from pneusus_hil.control.funnel import FunnelSettings, PpfFrontEnd
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.ppf import PerformanceFunction
from pneusus_hil.control.proposed_road import road_ready_parameters
from pneusus_hil.control.reference import (
    ConstantReference,
    ReferenceSample,
    RoadFollowingReference,
    SineReference,
)
from pneusus_hil.control.registry import make_controller
from pneusus_hil.errors import ConfigError

PERIOD_S = 0.002
ROAD_FOLLOWING = {"reference": {"kind": "road_following"}}


def _front_end(**settings: object) -> PpfFrontEnd:
    return PpfFrontEnd(PerformanceFunction(), FunnelSettings(**settings), PERIOD_S)


def test_the_limits_are_the_widest_funnels_trigger_in_replanning_mode_only() -> None:
    performance = PerformanceFunction()
    lower, upper = _front_end().error_limits_m
    assert upper == pytest.approx(0.97 * performance.kappa_upper * 0.1)
    assert lower == pytest.approx(-0.97 * performance.kappa_lower * 0.1)
    assert _front_end(maximum_rho_0_m=0.2).error_limits_m[1] == pytest.approx(2.0 * upper)
    assert _front_end(mode="paper").error_limits_m is None
    assert _front_end(beyond_widest="touch").error_limits_m is None


@pytest.mark.parametrize("prefilter_cutoff_hz", [0.0, 4.0])
def test_the_road_following_filter_shifts_its_heights_and_keeps_its_rate(
    prefilter_cutoff_hz: float,
) -> None:
    reference = RoadFollowingReference(1.0, 0.7, PERIOD_S, prefilter_cutoff_hz=prefilter_cutoff_hz)
    for index in range(200):  # a wheel rising at 0.5 m/s for 0.4 s
        sample = reference.step(index * PERIOD_S, 0.5 * index * PERIOD_S, 0.5)
    assert reference.keep_error_within(sample.height_m + 0.01, sample, -0.05, 0.05) is sample
    body_m = sample.height_m + 0.2
    moved = reference.keep_error_within(body_m, sample, -0.05, 0.05)
    assert moved.height_m == pytest.approx(body_m - 0.05, abs=1e-12)
    assert moved.velocity_m_s == sample.velocity_m_s
    assert reference.shifts == 1
    below = reference.keep_error_within(moved.height_m - 0.3, moved, -0.05, 0.05)
    assert below.height_m == pytest.approx(moved.height_m - 0.25, abs=1e-12)
    assert reference.shifts == 2
    # The next period continues from the shifted state, not from the old one.
    unshifted = RoadFollowingReference(1.0, 0.7, PERIOD_S, prefilter_cutoff_hz=prefilter_cutoff_hz)
    for index in range(200):
        unshifted.step(index * PERIOD_S, 0.5 * index * PERIOD_S, 0.5)
    after = reference.step(200 * PERIOD_S, 0.1, 0.5)
    reference_after = unshifted.step(200 * PERIOD_S, 0.1, 0.5)
    assert after.height_m - reference_after.height_m == pytest.approx(
        below.height_m - sample.height_m, rel=0.05)
    reference.reset()
    assert reference.shifts == 0


def test_constant_and_sine_references_never_move() -> None:
    sample = ReferenceSample(0.0)
    assert ConstantReference().keep_error_within(0.5, sample, -0.05, 0.05) is sample
    sine = SineReference(0.0, 0.01, 0.5)
    sine_sample = sine.step(0.1, 0.0, 0.0)
    assert sine.keep_error_within(0.5, sine_sample, -0.05, 0.05) is sine_sample


@pytest.mark.parametrize(("name", "table"), [
    ("proposed_road", {}), ("proposed", ROAD_FOLLOWING), ("ppf", ROAD_FOLLOWING),
])
def test_funnel_controllers_move_the_reference_instead_of_touching(
    name: str, table: dict
) -> None:
    """The body 20 cm above the wheel (far beyond the 10 cm widest funnel): with the default
    the error stays at the widest funnel's trigger (0.97 of it, proposed_road's 0.8) and nothing
    is touched; with ``touch`` the
    funnel is touched, as before this change."""
    results = {}
    for beyond in ("move_reference", "touch"):
        parameters = ControllerParameters.from_table({**table, "funnel": {"beyond_widest": beyond}})
        controller = make_controller(name, parameters, 1.0 / PERIOD_S)
        controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
        output = controller.step(PERIOD_S, Measurement(0.2, 0.0, 0.0, 0.0, 0.0, 550.0))
        results[beyond] = (controller.funnel_touches, output)
    touches, output = results["move_reference"]
    assert touches == 0
    parameters = ControllerParameters.from_table(table)
    funnel = (road_ready_parameters(parameters) if name == "proposed_road" else parameters).funnel
    trigger = funnel.trigger_fraction  # proposed_road re-plans at its own replan_fraction
    assert output.signals["tracking_error_m"] == pytest.approx(
        trigger * PerformanceFunction().kappa_upper * 0.1)
    assert output.signals["reference_height_m"] > 0.1
    assert results["touch"][0] == 1
    assert results["touch"][1].signals["reference_height_m"] == pytest.approx(0.0, abs=1e-6)


def test_the_paper_reference_is_never_moved() -> None:
    """proposed with the paper's x_d = 0 is still touched: a constant x_d is the objective."""
    controller = make_controller("proposed", ControllerParameters(), 1.0 / PERIOD_S)
    controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
    output = controller.step(PERIOD_S, Measurement(0.2, 0.0, 0.0, 0.0, 0.0, 550.0))
    assert controller.funnel_touches == 1 and output.signals["reference_height_m"] == 0.0


def test_the_setting_is_validated() -> None:
    assert ControllerParameters.from_table(
        {"funnel": {"beyond_widest": "touch"}}).funnel.beyond_widest == "touch"
    with pytest.raises(ConfigError, match="beyond_widest"):
        ControllerParameters.from_table({"funnel": {"beyond_widest": "jump"}})
    with pytest.raises(ValueError, match="beyond_widest"):
        dataclasses.replace(FunnelSettings(), beyond_widest="jump")


def test_a_reference_moved_for_longer_than_the_limit_stays_put_and_the_funnel_is_touched() -> None:
    """A body held 20 cm above the wheel is no road (the longest move measured on every suite
    road is 96 ms): after ``move_reference_limit_s`` = 0.5 s the reference stops following it,
    the funnel is touched (the daemon's supervision sees a lost controller again), and once e1
    is back within reach by itself the reference may move again."""
    controller = make_controller("proposed_road", ControllerParameters(), 1.0 / PERIOD_S)
    controller.step(0.0, Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 550.0))
    touches = []
    for k in range(1, 400):  # 0.8 s far above the wheel
        controller.step(k * PERIOD_S, Measurement(0.2, 0.0, 0.0, 0.0, 0.0, 550.0))
        touches.append(controller.funnel_touches)
    assert touches[240] == 0  # 0.48 s: still moving the reference
    # Touched only after the 0.5 s limit, within 0.2 s of it (the reference's own low-pass
    # move decides when e1 leaves the widest funnel: 0.59 s without the feed-forward guard,
    # 0.61 s with it, where the valve saturates less), then every period.
    first = next(k for k, count in enumerate(touches) if count > 0)
    assert 250 < first < 350
    assert touches[first:] == list(range(1, len(touches) - first + 1))
    # The body comes back to the reference: within reach, so the next excursion moves it again.
    reference_m = controller.step(400 * PERIOD_S, Measurement(
        0.0, 0.0, 0.0, 0.0, 0.0, 550.0)).signals["reference_height_m"]
    for k in range(401, 420):
        controller.step(k * PERIOD_S, Measurement(reference_m, 0.0, 0.0, 0.0, 0.0, 550.0))
    before = controller.funnel_touches
    controller.step(420 * PERIOD_S, Measurement(reference_m + 0.2, 0.0, 0.0, 0.0, 0.0, 550.0))
    assert controller.funnel_touches == before


def test_the_move_limit_is_validated() -> None:
    assert ControllerParameters.from_table(
        {"funnel": {"move_reference_limit_s": 2.0}}).funnel.move_reference_limit_s == 2.0
    with pytest.raises(ConfigError, match="move_reference_limit_s"):
        ControllerParameters.from_table({"funnel": {"move_reference_limit_s": 0.0}})
