"""Degraded operation beyond the hold: gaps bridged on the model-based prediction while the
road model says it is safe, up to ``bridge_limit_periods``; the timeout stays the hard stop
(simulated time, the bench of ``test_degraded_operation``)."""

from __future__ import annotations

import pytest

from pneusus_hil.can.frames import DaemonState, SensorFrame
from pneusus_hil.daemon.config import daemon_config_from_mapping
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.errors import ConfigError
from tests.faults.test_degraded_operation import CODEC, Bench


def missing_until_safe(bench: Bench, limit: int) -> int:
    """Missing frames (one per period) until the core leaves ACTIVE; at most ``limit``."""
    for gap in range(1, limit + 1):
        bench.period(send=False)
        if bench.core.state is not DaemonState.ACTIVE:
            return gap
    return limit + 1


@pytest.mark.parametrize("limit", [3, 4, 6])
def test_the_bridge_runs_to_its_limit_and_the_frame_after_it_is_accepted(limit: int) -> None:
    bench = Bench(bridge_limit_periods=limit)
    bench.run_until_active()
    assert bench.core.road_allows_bridging()  # smooth synthetic road, settled estimate
    steps = bench.core.counters.control_steps
    for _ in range(limit):
        bench.period(send=False)
    assert bench.core.state is DaemonState.ACTIVE
    bench.period()
    assert bench.core.state is DaemonState.ACTIVE
    assert bench.core.counters.held_periods == limit
    assert bench.core.counters.bridged_periods == limit - 2  # beyond the 2-period hold
    assert bench.core.counters.control_steps == steps + limit + 1
    counts = bench.core.monitor.counts(SensorFrame)
    assert counts.sequence == 0  # accepted across the gap; limit + 1 periods after the last
    # frame is also the hard timeout, which one counts is rounding (as for the hold)
    assert (counts.lost_frames, counts.timeout) in ((limit, 0), (0, 1))


@pytest.mark.parametrize("limit", [3, 6])
def test_the_bridge_stops_at_its_configured_limit_and_the_timeout_forces_safe(limit: int) -> None:
    bench = Bench(bridge_limit_periods=limit)
    bench.run_until_active()
    assert missing_until_safe(bench, limit + 3) == limit + 1
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.counters.held_periods == limit
    assert bench.core.monitor.counts(SensorFrame).timeout == 1  # the hard stop: limit + 1
    assert bench.core.counters.safe_episodes == {"sensor frames late or missing": 1}
    safe = [command for _, command in bench.commands if command.daemon_state is DaemonState.SAFE]
    assert safe and all(command.valve_voltage_v == 0.0 for command in safe)


def test_without_the_road_model_s_consent_the_ordinary_timeout_forces_safe() -> None:
    bench = Bench(bridge_limit_periods=6)
    bench.run_until_active()
    bench.core._bridge_intensity_m2_s = -1.0  # the road model says: rougher than allowed
    assert not bench.core.road_allows_bridging()
    assert missing_until_safe(bench, 8) == 3  # the 2-period hold, then the 3-period timeout
    assert bench.core.counters.held_periods == 2 and bench.core.counters.bridged_periods == 0


def test_without_a_bridge_limit_nothing_changes() -> None:
    bench = Bench()
    bench.run_until_active()
    assert missing_until_safe(bench, 8) == 3
    assert bench.core.monitor.counts(SensorFrame).timeout == 1


def test_bridge_settings_are_checked() -> None:
    with pytest.raises(ValueError, match=r"bridge_limit_periods = 7: allowed 0\.\.6"):
        CoreSettings(bridge_limit_periods=7)
    with pytest.raises(ValueError, match="bridge_road_class = 'F'"):
        CoreSettings(bridge_road_class="F")
    DaemonCore(CoreSettings(bridge_limit_periods=6), CODEC)


@pytest.mark.parametrize(("key", "value", "allowed"), [
    ("bridge_limit_periods", 7, "allowed: integer in [0, 6]"),
    ("bridge_limit_periods", 2.5, "must be an integer"),
    ("bridge_road_class", "F", "allowed: A, B, C, D, E"),
])
def test_config_errors_are_one_line_naming_file_field_value_and_range(
        key: str, value: object, allowed: str) -> None:
    with pytest.raises(ConfigError) as error:
        daemon_config_from_mapping({"daemon": {key: value}}, source="daemon.toml")
    text = str(error.value)
    assert "\n" not in text
    for part in ("daemon.toml", f"daemon.{key}", str(value), allowed):
        assert part in text, (part, text)


def test_the_config_reaches_the_core() -> None:
    from pneusus_hil.daemon.service import core_settings_from

    config = daemon_config_from_mapping({"daemon": {"bridge_limit_periods": 5,
                                                    "bridge_road_class": "C"}})
    settings = core_settings_from(config)
    assert (settings.bridge_limit_periods, settings.bridge_road_class) == (5, "C")


@pytest.mark.slow
def test_bridging_turns_most_short_bursts_into_no_safe_episode_and_keeps_the_funnel() -> None:
    """The closed loop through the daemon core at 1 kHz with 2 % of the sensor frames lost in
    bursts of 4 (what a loaded host does to a real-time loop): with the bridge the paper
    scenario keeps control through most gaps, and comfort stays close to the fault-free run."""
    import dataclasses

    from plant_emulator.faults import FaultSpec
    from pneusus_hil.faults.bench import BackToBackBench, BenchSettings
    from pneusus_hil.sim.scenario import paper_scenario

    def run(bridge_limit_periods: int, probability: float) -> tuple[int, float, int]:
        spec = FaultSpec("drop", 0.0, parameters={"probability": probability,
                                                  "burst_frames": 4}, seed=1)
        scenario = dataclasses.replace(paper_scenario(), faults=(spec,))
        settings = BenchSettings(core=CoreSettings(
            controller="proposed_road", rate_hz=1000.0,
            bridge_limit_periods=bridge_limit_periods))
        bench = BackToBackBench(scenario, settings, duration_s=6.0)
        result = bench.run()
        episodes = sum(bench.core.counters.safe_episodes.values())
        return (episodes, float(result.kpis["rms_acceleration_iso_wk_m_s2"]),
                bench.core.controller.funnel_touches)

    without, wk_without, _ = run(0, 0.02)
    bridged, wk_bridged, touches = run(6, 0.02)
    _, wk_clean, _ = run(6, 0.0)
    assert without >= 20 and bridged * 5 <= without
    assert touches == 0
    assert wk_bridged < wk_without and wk_bridged < 1.3 * wk_clean
