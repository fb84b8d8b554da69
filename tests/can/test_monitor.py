"""Receive monitor: every failure kind detected and counted, no partial update, timeouts."""

from __future__ import annotations

import can
import pytest

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    SensorFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.can.monitor import MonitorSettings, ReceiveCounts, ReceiveMonitor
from pneusus_hil.errors import ConfigError

SENSOR_ID = 0x100
PERIOD_S = 0.002


def sensor_bytes(codec: Codec, counter: int, body_height_m: float = 0.0) -> bytes:
    return codec.encode(SensorFrame(body_height_m, 0.0, 0.0, counter=counter))


def sensor_monitor(codec: Codec, **settings: object) -> ReceiveMonitor:
    return ReceiveMonitor(codec, [SensorFrame], MonitorSettings(**settings))  # type: ignore[arg-type]


def feed(monitor: ReceiveMonitor, codec: Codec, counters: list[int], start_s: float = 0.0):
    """Send sensor frames with the given counters every period; body height = counter in mm."""
    results = []
    for index, counter in enumerate(counters):
        results.append(monitor.on_frame(start_s + index * PERIOD_S, SENSOR_ID,
                                        sensor_bytes(codec, counter, counter * 1e-3)))
    return results


def height_mm(monitor: ReceiveMonitor) -> float:
    latest = monitor.latest(SensorFrame)
    assert isinstance(latest, SensorFrame)
    return round(latest.body_height_m * 1e3, 6)


def test_in_order_frames_are_accepted_and_decoded(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    results = feed(monitor, codec, [1, 2, 3])
    assert [r.counter for r in results] == [1, 2, 3]  # type: ignore[union-attr]
    assert height_mm(monitor) == 3.0
    assert monitor.counts(SensorFrame) == ReceiveCounts(accepted=3)


def test_flipped_bit_is_rejected_counted_and_the_next_valid_frame_accepted(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    feed(monitor, codec, [1])
    corrupted = bytearray(sensor_bytes(codec, 2, 0.002))
    corrupted[3] ^= 0x10
    assert monitor.on_frame(0.002, SENSOR_ID, corrupted) is None
    assert monitor.counts(SensorFrame).crc == 1
    assert height_mm(monitor) == 1.0  # no partial update
    accepted = monitor.on_frame(0.004, SENSOR_ID, sensor_bytes(codec, 2, 0.002))
    assert isinstance(accepted, SensorFrame) and accepted.counter == 2
    assert height_mm(monitor) == 2.0
    assert monitor.counts(SensorFrame).skipped == 0


def test_repeated_counter_is_rejected_counted_and_the_next_valid_frame_accepted(
        codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    feed(monitor, codec, [1])
    assert monitor.on_frame(0.002, SENSOR_ID, sensor_bytes(codec, 1, 0.009)) is None
    assert monitor.counts(SensorFrame).repeated == 1
    assert height_mm(monitor) == 1.0
    assert monitor.on_frame(0.004, SENSOR_ID, sensor_bytes(codec, 2, 0.002)) is not None
    assert height_mm(monitor) == 2.0


def test_skipped_counter_is_counted_the_newer_frame_kept_and_the_next_accepted(
        codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    results = feed(monitor, codec, [1, 3, 4])
    assert all(result is not None for result in results)
    counts = monitor.counts(SensorFrame)
    assert (counts.skipped, counts.lost_frames, counts.accepted) == (1, 1, 3)
    assert monitor.health(SensorFrame).failure_score == 0  # +1 for the gap, -1 for frame 4


def test_skipped_counter_is_rejected_when_no_loss_is_allowed(codec: Codec) -> None:
    monitor = sensor_monitor(codec, max_delta_counter=1)
    results = feed(monitor, codec, [1, 3, 4])
    assert results[1] is None and results[2] is not None
    assert monitor.counts(SensorFrame).sequence == 1
    assert height_mm(monitor) == 4.0


def test_counter_jump_is_rejected_then_resynchronised(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    results = feed(monitor, codec, [1, 6, 7])
    assert results[1] is None and results[2] is not None
    assert monitor.counts(SensorFrame).sequence == 1
    assert height_mm(monitor) == 7.0


def test_reordered_older_frame_never_overwrites_a_newer_value(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    results = feed(monitor, codec, [1, 2, 4, 3, 5])
    assert [result is not None for result in results] == [True, True, True, False, True]
    counts = monitor.counts(SensorFrame)
    assert (counts.skipped, counts.sequence, counts.accepted) == (1, 1, 4)
    assert height_mm(monitor) == 5.0


def test_counter_wraps_from_15_to_0(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    assert all(result is not None for result in feed(monitor, codec, [14, 15, 0, 1]))
    assert monitor.counts(SensorFrame).failures == 0


@pytest.mark.parametrize("length", [0, 7])
def test_wrong_length_is_rejected_counted_and_the_next_valid_frame_accepted(
        codec: Codec, length: int) -> None:
    monitor = sensor_monitor(codec)
    feed(monitor, codec, [1])
    assert monitor.on_frame(0.002, SENSOR_ID, sensor_bytes(codec, 2)[:length]) is None
    assert monitor.counts(SensorFrame).length == 1
    assert monitor.on_frame(0.004, SENSOR_ID, sensor_bytes(codec, 2, 0.002)) is not None
    assert height_mm(monitor) == 2.0


def test_value_outside_the_dbc_range_is_rejected(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    protection = codec.spec(SensorFrame).e2e
    assert protection is not None
    out_of_range = protection.protect(bytes.fromhex("00 00 00 00 00 00 FF FF"), counter=1)
    assert monitor.on_frame(0.0, SENSOR_ID, out_of_range) is None
    assert monitor.counts(SensorFrame).out_of_range == 1
    assert monitor.latest(SensorFrame) is None


def test_unknown_and_unwatched_identifiers(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    assert monitor.on_frame(0.0, 0x7FF, bytes(8)) is None
    assert monitor.on_frame(0.0, SENSOR_ID, sensor_bytes(codec, 1), is_extended_id=True) is None
    command = codec.encode(ValveCommandFrame(0.0, ControllerSelection.PASSIVE, DaemonState.INIT))
    assert monitor.on_frame(0.0, 0x110, command) is None
    totals = monitor.counts()
    assert (totals.unknown_id, totals.ignored, totals.accepted) == (2, 1, 0)
    assert monitor.on_message(0.001, can.Message(is_error_frame=True)) is None
    assert monitor.counts().ignored == 2


def test_sensor_timeout_is_at_most_3_periods_and_counted_once_per_outage(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    health = monitor.health(SensorFrame)
    assert health.period_s == PERIOD_S
    assert health.timeout_s == pytest.approx(3 * PERIOD_S)
    feed(monitor, codec, [1])
    monitor.check(0.006)
    assert monitor.is_valid(SensorFrame)
    monitor.check(0.0061)
    assert not monitor.is_valid(SensorFrame)
    monitor.check(0.1)
    assert monitor.counts(SensorFrame).timeout == 1
    # After the outage the first intact frame is accepted whatever its counter.
    assert monitor.on_frame(0.102, SENSOR_ID, sensor_bytes(codec, 9)) is not None
    assert monitor.is_valid(SensorFrame)


def test_timeout_follows_the_configured_control_period(codec: Codec) -> None:
    monitor = sensor_monitor(codec, control_period_s=0.001)
    assert monitor.health(SensorFrame).timeout_s == pytest.approx(0.003)
    request_monitor = ReceiveMonitor(codec, [SupervisorRequest],
                                     MonitorSettings(control_period_s=0.001))
    assert request_monitor.health(SupervisorRequest).timeout_s == pytest.approx(0.3)


def test_never_received_message_times_out_from_the_first_call(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    monitor.check(10.0)
    monitor.check(10.007)
    assert monitor.counts(SensorFrame).timeout == 1
    assert not monitor.all_valid


def test_failure_score_saturates_and_recovers_with_hysteresis(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    feed(monitor, codec, [1])
    bad = bytearray(sensor_bytes(codec, 2))
    bad[0] ^= 0xFF
    for index in range(7):
        monitor.on_frame(0.001 + index * 1e-4, SENSOR_ID, bad)
    health = monitor.health(SensorFrame)
    assert (health.failure_score, health.healthy) == (5, False)
    # A good frame updates the value but the message stays invalid until the score is back at 0.
    t_s = 0.002
    for counter in range(2, 6):
        assert monitor.on_frame(t_s, SENSOR_ID, sensor_bytes(codec, counter)) is not None
        t_s += PERIOD_S
        assert not monitor.is_valid(SensorFrame)
    monitor.on_frame(t_s, SENSOR_ID, sensor_bytes(codec, 6))
    health = monitor.health(SensorFrame)
    assert (health.failure_score, health.healthy, health.valid) == (0, True, True)


def test_aggregate_validity_recovers_after_5_good_checks_and_drops_at_once(codec: Codec) -> None:
    monitor = ReceiveMonitor(codec, [SensorFrame, SupervisorRequest])
    request = codec.encode(SupervisorRequest(True, ControllerSelection.PROPOSED, counter=1))
    monitor.on_frame(0.0, 0x180, request)
    history = []
    for index in range(8):
        t_s = index * PERIOD_S
        monitor.on_frame(t_s, SENSOR_ID, sensor_bytes(codec, (index + 1) % 16))
        history.append(monitor.check(t_s))
    assert history == [False] * 4 + [True] * 4
    assert monitor.check(0.014 + 3 * PERIOD_S + 1e-4) is False  # sensor timed out
    assert monitor.is_valid(SupervisorRequest) and not monitor.is_valid(SensorFrame)


def test_time_may_not_go_backwards(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    monitor.check(1.0)
    with pytest.raises(ValueError, match="may not go backwards"):
        monitor.on_frame(0.5, SENSOR_ID, sensor_bytes(codec, 1))


def test_counts_become_a_saturating_diagnostics_frame(codec: Codec) -> None:
    monitor = sensor_monitor(codec)
    for index in range(300):
        monitor.on_frame(index * 1e-5, 0x7FF, bytes(8))
    frame = monitor.diagnostics_frame()
    assert frame.unknown_id_count == 255 and frame.crc_failure_count == 0
    assert codec.decode(0x320, codec.encode(frame)) == frame


@pytest.mark.parametrize(("name", "value"), [
    ("timeout_periods", 7.5), ("timeout_periods", 1.0), ("max_delta_counter", 0),
    ("max_delta_counter", 8), ("control_period_s", 0.0),
])
def test_settings_are_validated(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=name):
        MonitorSettings(**{name: value})  # type: ignore[arg-type]
