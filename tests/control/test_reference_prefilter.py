"""The pre-filtered (third-order) road-following reference: exact ZOH, derivatives from the
wheel height alone, bounded x_d''' under sensor noise, schedule and warm reset, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import (
    ReferenceSettings,
    RoadFollowingReference,
    make_reference,
    zoh_third_order,
)
from tests.control.scenario_errors import assert_bad_scenario_names

PERIOD_S = 2e-3


def _noisy_wheel(count: int, std_m: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A slow road (2 cm at 0.7 Hz) plus white height noise (m), and the velocity an estimator
    without a model would give: the backward difference of the noisy heights (m/s)."""
    t_s = np.arange(count) * PERIOD_S
    height = 0.02 * np.sin(2.0 * math.pi * 0.7 * t_s)
    height += np.random.default_rng(seed).normal(0.0, std_m, count)
    velocity = np.diff(height, prepend=height[0]) / PERIOD_S
    return height, velocity


def _run(reference: RoadFollowingReference, height: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Samples as rows (x_d, x_d', x_d'', x_d''') of a reference driven by the wheel."""
    return np.array(
        [
            tuple(reference.step(k * PERIOD_S, float(z), float(v)))
            for k, (z, v) in enumerate(zip(height, velocity, strict=True))
        ]
    )


@pytest.mark.parametrize("damping", [0.7, 1.0, 1.5])
@pytest.mark.parametrize(
    ("cutoff_hz", "prefilter_cutoff_hz", "period_s"),
    [(0.5, 4.0, 2e-3), (1.2, 4.0, 1e-3), (1.0, 1.0, 5e-3), (0.8, 20.0, 2e-3)],
)
def test_third_order_zoh_equals_scipy_cont2discrete(
    cutoff_hz: float, prefilter_cutoff_hz: float, period_s: float, damping: float
) -> None:
    """Including a pre-filter pole on the second-order pair (1 Hz, damping 1)."""
    from scipy.signal import cont2discrete

    omega, pole = 2.0 * math.pi * cutoff_hz, 2.0 * math.pi * prefilter_cutoff_hz
    a = np.array(
        [
            [-pole, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [omega * omega, -omega * omega, -2.0 * damping * omega],
        ]
    )
    b = np.array([[pole], [0.0], [0.0]])
    ad, bd, *_ = cont2discrete((a, b, np.eye(3), np.zeros((3, 1))), period_s, method="zoh")
    transition, input_vector = zoh_third_order(cutoff_hz, damping, prefilter_cutoff_hz, period_s)
    assert np.allclose(transition, ad, rtol=0.0, atol=1e-12)
    assert np.allclose(input_vector, bd[:, 0], rtol=0.0, atol=1e-12)


def test_prefiltered_step_response_is_the_continuous_one() -> None:
    """A held unit step: every sample's x_d and x_d' equal the continuous third-order response
    w^2 w_p / ((s + w_p)(s^2 + 2 d w s + w^2)) and its rate."""
    from scipy.signal import lti

    reference = RoadFollowingReference(1.0, 0.7, PERIOD_S, prefilter_cutoff_hz=4.0)
    reference.step(0.0, 0.0, 0.0)
    samples = np.array([tuple(reference.step(k * PERIOD_S, 1.0, 0.0)) for k in range(1, 1500)])
    omega, pole = 2.0 * math.pi, 2.0 * math.pi * 4.0
    denominator = np.polymul([1.0, pole], [1.0, 2.0 * 0.7 * omega, omega * omega])
    t_s = np.arange(len(samples)) * PERIOD_S
    _, height = lti([omega * omega * pole], denominator).step(T=t_s)
    _, velocity = lti([omega * omega * pole, 0.0], denominator).step(T=t_s)
    assert np.max(np.abs(samples[:, 0] - height)) < 1e-9
    assert np.max(np.abs(samples[:, 1] - velocity)) < 1e-8


def test_prefiltered_derivatives_do_not_use_the_wheel_velocity() -> None:
    """Same heights, different velocity arguments: the same samples (the second-order
    filter's jerk takes the velocity, so there they differ)."""
    height, velocity = _noisy_wheel(2000, 3e-4)
    third = [RoadFollowingReference(0.5, 1.0, PERIOD_S, prefilter_cutoff_hz=4.0) for _ in "ab"]
    assert np.array_equal(_run(third[0], height, velocity), _run(third[1], height, 0 * velocity))
    second = [RoadFollowingReference(0.5, 1.0, PERIOD_S) for _ in "ab"]
    jerks = _run(second[0], height, velocity)[:, 3], _run(second[1], height, 0 * velocity)[:, 3]
    assert not np.allclose(*jerks)


def test_prefiltered_derivatives_are_consistent_with_the_state_over_each_period() -> None:
    """On a noisy held input x_d'' is a function of the state, so the next sample is this
    one's Taylor expansion up to the jerk: each of x_d'', x_d' and x_d is extrapolated over a
    period with an error well below the jerk's own term (h |x_d'''|, h^2/2 |x_d'''| and
    h^3/6 |x_d'''|; the error is one order of h w_p higher). The second-order filter's x_d''
    jumps with every input step, so there the first check fails."""
    height, velocity = _noisy_wheel(3000, 3e-4)
    h = PERIOD_S
    for prefilter_hz in (4.0, 0.0):
        reference = RoadFollowingReference(0.5, 1.0, PERIOD_S, prefilter_cutoff_hz=prefilter_hz)
        samples = _run(reference, height, velocity)
        now, later = samples[:-1], samples[1:]
        jerk = np.max(np.abs(now[:, 3]))
        errors = (
            later[:, 2] - (now[:, 2] + h * now[:, 3]),
            later[:, 1] - (now[:, 1] + h * (now[:, 2] + h * now[:, 3] / 2)),
            later[:, 0] - (now[:, 0] + h * (now[:, 1] + h * (now[:, 2] / 2 + h * now[:, 3] / 6))),
        )
        ratios = [
            np.max(np.abs(error)) / (scale * jerk)
            for error, scale in zip(errors, (h, h * h / 2, h**3 / 6), strict=True)
        ]
        if prefilter_hz:
            assert max(ratios) < 0.1
        else:
            assert ratios[0] > 1.0  # the check is not trivially satisfied


def test_height_noise_gives_a_bounded_jerk() -> None:
    """0.3 mm white noise on the wheel height: x_d''' of the pre-filtered reference is about
    w^2 w_p sigma (the pre-filter's rate), and at least 20 times below the second-order
    filter's, whose jerk takes w^2 times the differentiated noise (w^2 sigma sqrt(2) / h)."""
    std_m = 3e-4
    height, velocity = _noisy_wheel(5000, std_m)
    omega, pole = 2.0 * math.pi * 1.2, 2.0 * math.pi * 4.0
    jerks = {}
    for prefilter_hz in (4.0, 0.0):
        reference = RoadFollowingReference(1.2, 1.0, PERIOD_S, prefilter_cutoff_hz=prefilter_hz)
        samples = _run(reference, height, velocity)[1000:]
        noise_free = _run(
            RoadFollowingReference(1.2, 1.0, PERIOD_S, prefilter_cutoff_hz=prefilter_hz),
            *_noisy_wheel(5000, 0.0),
        )[1000:]
        jerks[prefilter_hz] = float(np.sqrt(np.mean((samples[:, 3] - noise_free[:, 3]) ** 2)))
    assert jerks[4.0] < 1.5 * omega * omega * pole * std_m
    assert jerks[4.0] * 20.0 < jerks[0.0]


def test_prefiltered_warm_reset_restarts_on_the_wheel_and_keeps_the_schedule() -> None:
    reference = RoadFollowingReference(
        0.5,
        1.0,
        PERIOD_S,
        offset_m=0.01,
        high_cutoff_hz=1.2,
        demand_time_constant_s=0.5,
        prefilter_cutoff_hz=4.0,
    )
    assert reference.order == 3
    first = reference.step(0.0, 0.03, 0.7)
    assert tuple(first) == (pytest.approx(0.04), 0.0, 0.0, 0.0)
    for index in range(1, 2000):  # always saturated: the cut-off rises to 1.2 Hz
        reference.observe_command(True)
        reference.step(index * PERIOD_S, 0.03 + 0.01 * math.sin(index * 0.01), 0.0)
    assert reference.cutoff_hz == pytest.approx(1.2)
    demand = reference.demand
    reference.warm_reset()
    restarted = reference.step(0.0, -0.02, 0.3)
    assert tuple(restarted) == (pytest.approx(-0.01), 0.0, 0.0, 0.0)
    assert reference.demand == demand and reference.cutoff_hz == pytest.approx(1.2)
    reference.reset()
    assert reference.demand == 0.0 and reference.cutoff_hz == 0.5


def test_the_prefilter_is_configured_and_validated() -> None:
    settings = ReferenceSettings(kind="road_following", prefilter_cutoff_hz=4.0)
    built = make_reference(settings, 0.0, PERIOD_S)
    assert isinstance(built, RoadFollowingReference) and built.order == 3
    assert built.prefilter_cutoff_hz == 4.0
    assert make_reference(ReferenceSettings(kind="road_following"), 0.0, PERIOD_S).order == 2
    parameters = ControllerParameters.from_table(
        {"proposed_road": {"reference": {"prefilter_cutoff_hz": 0.0}}}
    )
    assert parameters.proposed_road.reference.prefilter_cutoff_hz == 0.0
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            ReferenceSettings(prefilter_cutoff_hz=bad)
        with pytest.raises(ValueError):
            RoadFollowingReference(1.0, 1.0, PERIOD_S, prefilter_cutoff_hz=bad)


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (
            "[controller.proposed_road.reference]\nprefilter_cutoff_hz = 60.0\n",
            "controller.proposed_road.reference.prefilter_cutoff_hz = 60.0: "
            "allowed: >= 0 and <= 50",
        ),
        (
            "[controller.reference]\nprefilter_cutoff_hz = -1.0\n",
            "controller.reference.prefilter_cutoff_hz = -1.0: allowed: >= 0 and <= 50",
        ),
        (
            "[controller.reference]\nprefilter_cutoff_hz = 'high'\n",
            "controller.reference.prefilter_cutoff_hz",
        ),
    ],
)
def test_a_bad_prefilter_names_file_field_value_and_range(
    tmp_path, content: str, expected: str
) -> None:
    assert_bad_scenario_names(tmp_path, content, expected)


def test_proposed_road_uses_the_prefiltered_reference_and_the_paper_controllers_do_not() -> None:
    from pneusus_hil.control.reference import ConstantReference
    from pneusus_hil.control.registry import make_controller

    road = make_controller("proposed_road", ControllerParameters(), 500.0)
    assert isinstance(road.reference, RoadFollowingReference)  # type: ignore[attr-defined]
    assert road.reference.order == 3  # type: ignore[attr-defined]
    assert road.reference.prefilter_cutoff_hz == 4.0  # type: ignore[attr-defined]
    for name in ("backstepping", "cfc", "ppf", "proposed", "skyhook", "lqr"):
        controller = make_controller(name, ControllerParameters(), 500.0)
        assert isinstance(controller.reference, ConstantReference)  # type: ignore[attr-defined]
    assert ControllerParameters().reference.prefilter_cutoff_hz == 0.0


@pytest.mark.parametrize("prefilter_hz", [4.0, 0.0])
def test_a_moving_schedule_keeps_the_acceleration_continuous(prefilter_hz: float) -> None:
    """The cut-off moves continuously between its tables: with the wheel 10 cm from the
    reference and the demand rising through every table, x_d'' changes from one period to
    the next by little more than its own jerk accounts for (the jerk neglects the cut-off's
    change: 4-5 mm/s^2 here). Nearest-table picking stepped it by about d(w^2) (y - x_d) at
    each of the 24 crossings: 0.047-0.051 m/s^2 here."""
    reference = RoadFollowingReference(
        0.5, 1.0, PERIOD_S, high_cutoff_hz=1.2, demand_time_constant_s=0.5,
        prefilter_cutoff_hz=prefilter_hz,
    )
    reference.step(0.0, 0.0, 0.0)
    previous = reference.step(PERIOD_S, 0.0, 0.0)
    worst = 0.0
    cutoffs = []
    for index in range(2, 1500):
        reference.observe_command(True)
        wheel_m = 0.1 * math.sin(2.0 * math.pi * 0.2 * index * PERIOD_S)
        wheel_rate = 0.1 * 2.0 * math.pi * 0.2 * math.cos(2.0 * math.pi * 0.2 * index * PERIOD_S)
        sample = reference.step(index * PERIOD_S, wheel_m, wheel_rate)
        expected = 0.5 * (previous.jerk_m_s3 + sample.jerk_m_s3) * PERIOD_S
        worst = max(worst, abs(sample.acceleration_m_s2 - previous.acceleration_m_s2 - expected))
        cutoffs.append(reference.cutoff_hz)
        previous = sample
    assert cutoffs[0] < 0.6 and cutoffs[-1] == pytest.approx(1.2)
    assert len(set(cutoffs)) > 100  # it moved through many values, not 25
    assert worst < 0.015
