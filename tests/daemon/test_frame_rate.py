"""The sensor frames' rate against rate_hz: a warning, once, in real time."""

from __future__ import annotations

import random

import pytest

from pneusus_hil.daemon.frame_rate import FrameRateCheck

PERIOD_S = 0.002


def _times(interval_s: float, count: int, jitter_s: float = 0.0, seed: int = 1) -> list[float]:
    generator = random.Random(seed)
    return [k * interval_s + generator.uniform(0.0, jitter_s) for k in range(count)]


def _warnings(check: FrameRateCheck, times_s: list[float]) -> list[str]:
    return [text for t_s in times_s if (text := check.update(t_s)) is not None]


def test_frames_at_the_configured_rate_with_jitter_raise_nothing() -> None:
    check = FrameRateCheck(PERIOD_S)
    assert _warnings(check, _times(PERIOD_S, 5000, jitter_s=0.0015)) == []
    assert check.mean_interval_s == pytest.approx(PERIOD_S, rel=0.01)


@pytest.mark.parametrize(("interval_s", "hertz"), [(0.004, "250"), (0.001, "1000")])
def test_frames_at_another_rate_are_reported_once(interval_s: float, hertz: str) -> None:
    check = FrameRateCheck(PERIOD_S)
    warnings = _warnings(check, _times(interval_s, 3000, jitter_s=0.0002))
    assert len(warnings) == 1
    assert f"({hertz} Hz)" in warnings[0] and "rate_hz = 500" in warnings[0]
    assert check.warned


def test_outages_and_lost_frames_are_not_counted_as_a_slow_rate() -> None:
    """Every tenth frame lost and a 1 s outage: the intervals beyond 4 periods are left out."""
    times_s = [t_s for k, t_s in enumerate(_times(PERIOD_S, 4000)) if k % 10 != 5]
    times_s += [times_s[-1] + 1.0 + k * PERIOD_S for k in range(1000)]
    assert _warnings(FrameRateCheck(PERIOD_S), times_s) == []


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="tolerance"):
        FrameRateCheck(PERIOD_S, tolerance=1.5)
