"""The road-following reference's travel demand (:mod:`pneusus_hil.control.reference`): a
lasting lag behind a change of road level raises the scheduled cut-off as a saturated valve
does; a sine does not; off, the filter is the one before, float for float (README, hills)."""

from __future__ import annotations

import math

import pytest

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.reference import ReferenceSettings, RoadFollowingReference
from tests.control.scenario_errors import assert_bad_scenario_names

PERIOD_S = 2e-3
SCHEDULE = {"high_cutoff_hz": 1.2, "demand_time_constant_s": 3.0, "demand_full_fraction": 0.5,
            "prefilter_cutoff_hz": 4.0}


def _reference(**travel: float) -> RoadFollowingReference:
    return RoadFollowingReference(0.5, 1.0, PERIOD_S, **SCHEDULE, **travel)


def _ride(reference: RoadFollowingReference, road, seconds: float) -> list[tuple[float, ...]]:
    """Step the reference over ``road(t)`` (m) with an idle valve; the samples and cut-offs."""
    rows = []
    for k in range(round(seconds / PERIOD_S)):
        sample = reference.step(k * PERIOD_S, road(k * PERIOD_S), 0.0)
        reference.observe_command(False)
        rows.append((*sample, reference.cutoff_hz))
    return rows


def _hill(t_s: float) -> float:
    """25 cm over 2 s (a half-cosine ramp from 1 s), then level."""
    tau = min(max(t_s - 1.0, 0.0), 2.0)
    return 0.125 * (1.0 - math.cos(math.pi * tau / 2.0))


def test_a_hill_raises_the_cut_off_and_shortens_the_lag() -> None:
    plain = _ride(_reference(), _hill, 4.0)
    travel = _ride(_reference(travel_demand_start_m=0.01, travel_demand_full_m=0.02), _hill, 4.0)
    assert max(row[-1] for row in plain) == 0.5  # an idle valve never moves the schedule
    assert max(row[-1] for row in travel) > 0.6
    lag = [abs(_hill(k * PERIOD_S) - row[0]) for k, row in enumerate(plain)]
    lag_travel = [abs(_hill(k * PERIOD_S) - row[0]) for k, row in enumerate(travel)]
    assert max(lag_travel) < 0.9 * max(lag)


@pytest.mark.parametrize(("amplitude_m", "frequency_hz", "highest_hz"),
                         [(0.02, 1.0, 0.5), (0.05, 2.0, 0.51), (0.05, 1.0, 0.9)])
def test_a_sine_moves_it_less_than_a_hill(
        amplitude_m: float, frequency_hz: float, highest_hz: float) -> None:
    """The mean of a sine's lag is the sine attenuated (a 1 Hz one to about 30 %)."""
    travel = _ride(_reference(travel_demand_start_m=0.01, travel_demand_full_m=0.02),
                   lambda t: amplitude_m * math.sin(2.0 * math.pi * frequency_hz * t), 6.0)
    assert max(row[-1] for row in travel) <= highest_hz
    hill = _ride(_reference(travel_demand_start_m=0.01, travel_demand_full_m=0.02), _hill, 4.0)
    assert max(row[-1] for row in hill) == pytest.approx(1.2)


def test_off_it_is_the_filter_before_float_for_float() -> None:
    road = lambda t: 0.03 * math.sin(3.0 * t) + _hill(t)  # noqa: E731
    assert _ride(_reference(), road, 3.0) == _ride(
        _reference(travel_demand_start_m=0.01, travel_demand_full_m=0.0), road, 3.0)


def test_a_warm_start_forgets_the_lag() -> None:
    reference = _reference(travel_demand_start_m=0.01, travel_demand_full_m=0.02)
    _ride(reference, _hill, 2.0)
    assert reference.mean_lag_m != 0.0
    reference.warm_reset()
    assert reference.mean_lag_m == 0.0


def test_the_settings_are_checked_and_read_from_the_proposed_road_table() -> None:
    with pytest.raises(ValueError):
        ReferenceSettings(travel_demand_start_m=0.02, travel_demand_full_m=0.01)
    with pytest.raises(ValueError):
        ReferenceSettings(travel_demand_mean_time_s=0.0)
    parameters = ControllerParameters.from_table({"proposed_road": {"reference": {
        "travel_demand_start_m": 0.01, "travel_demand_full_m": 0.02}}})
    reference = parameters.proposed_road.reference
    assert (reference.travel_demand_start_m, reference.travel_demand_full_m) == (0.01, 0.02)
    assert reference.cutoff_hz == 0.5 and reference.prefilter_cutoff_hz == 4.0  # defaults kept


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[controller.proposed_road.reference]\ntravel_demand_full_m = 2.0\n",
         "controller.proposed_road.reference.travel_demand_full_m = 2.0: allowed: >= 0 and <= 1"),
        ("[controller.proposed_road.reference]\ntravel_demand_mean_time_s = 0.0\n",
         "controller.proposed_road.reference.travel_demand_mean_time_s = 0.0: allowed:"),
    ],
)
def test_a_bad_travel_demand_names_file_field_value_and_range(
    tmp_path, content: str, expected: str
) -> None:
    assert_bad_scenario_names(tmp_path, content, expected)
