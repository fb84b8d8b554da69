"""The offline sensor path's copy of the daemon's reaction to a saturated height
(:mod:`pneusus_hil.sim.range_supervision`): 0 V from the saturated period, the daemon's
recovery count, a bumpless restart from the restarted estimate, time from zero."""

from __future__ import annotations

from pneusus_hil.control.base import ControlOutput, Measurement
from pneusus_hil.sim.range_supervision import RangeSupervision

PERIOD_S = 0.002
LIMITS_M = (-0.32767, 0.32767)


class _Recording:
    """A controller that answers 1 V and records its calls."""

    name = "recording"
    period_s = PERIOD_S
    signal_names = ("reference_height_m",)

    def __init__(self) -> None:
        self.resets: list[tuple] = []
        self.steps: list[tuple[float, Measurement]] = []

    def reset(self, *args: object) -> None:
        self.resets.append(args)

    def step(self, t_s: float, measurement: Measurement) -> ControlOutput:
        self.steps.append((t_s, measurement))
        return ControlOutput(1.0, {"reference_height_m": 0.01 * len(self.steps)})


def _supervised(recover_periods: int = 3) -> tuple[RangeSupervision, _Recording, Measurement]:
    inner = _Recording()
    restarted = Measurement(0.3, 0.0, 0.3, 0.0, 0.0)
    supervision = RangeSupervision(inner, lambda: restarted, lambda: 0.0, recover_periods,
                                   command_rate_limit_v_s=2500.0, limits_m=LIMITS_M)
    return supervision, inner, restarted


def _period(supervision: RangeSupervision, k: int, height_m: float) -> ControlOutput:
    supervision.saw_height(height_m)
    supervision.saw_height(0.0)  # the wheel
    return supervision.step(k * PERIOD_S, Measurement(height_m, 0.0, 0.0, 0.0, 0.0))


def test_in_range_every_call_passes_through() -> None:
    supervision, inner, _ = _supervised()
    outputs = [_period(supervision, k, 0.3) for k in range(5)]
    assert [output.valve_voltage_v for output in outputs] == [1.0] * 5
    assert [t for t, _ in inner.steps] == [k * PERIOD_S for k in range(5)]
    assert supervision.engaged and supervision.safe_episodes == 0


def test_a_saturated_height_holds_0_v_until_the_daemon_would_re_engage() -> None:
    supervision, inner, restarted = _supervised(recover_periods=3)
    _period(supervision, 0, 0.1)
    held = inner.steps[-1]
    voltages = [_period(supervision, k, LIMITS_M[1]).valve_voltage_v for k in (1, 2)]
    voltages += [_period(supervision, k, 0.3).valve_voltage_v for k in (3, 4, 5, 6, 7)]
    # SAFE while saturated and for 3 good periods (the third moves to STANDBY), then ACTIVE.
    assert voltages == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    assert supervision.safe_episodes == 1 and supervision.safe_periods == 5
    assert len(inner.steps) == 3 and inner.steps[0] == held
    assert inner.resets[-1] == (restarted, 0.0, 2500.0)  # bumpless, from the restart
    assert [t for t, _ in inner.steps[1:]] == [0.0, PERIOD_S]  # time since engagement
    assert inner.steps[1][1] is restarted


def test_safe_periods_hold_the_last_signals_at_0_v() -> None:
    supervision, _, _ = _supervised()
    engaged = _period(supervision, 0, 0.1)
    safe = _period(supervision, 1, LIMITS_M[0])
    assert safe.valve_voltage_v == 0.0 and safe.valid
    assert safe.signals == engaged.signals


def test_a_saturation_while_recovering_restarts_the_count() -> None:
    supervision, _, _ = _supervised(recover_periods=3)
    heights = [LIMITS_M[1], 0.3, 0.3, LIMITS_M[1], 0.3, 0.3, 0.3, 0.3]
    voltages = [_period(supervision, k, h).valve_voltage_v for k, h in enumerate(heights)]
    assert voltages == [0.0] * 7 + [1.0]
    assert supervision.safe_episodes == 1
