"""Authenticated sensor frames on the daemon core, in simulated time: replay, injection, restart.

"Reaches the controller" is observed where it matters: every sample the estimator (and so the
controller) is given is recorded, and compared with the genuine stream.
"""

from __future__ import annotations

import itertools
import math
import random
from pathlib import Path

import pytest

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    CommandAuthenticationFrame,
    DaemonState,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.can.secoc import SecOcKey, StreamSender, StreamVerifier
from pneusus_hil.daemon.config import SecuritySettings, daemon_config_from_mapping
from pneusus_hil.daemon.core import CoreSettings, DaemonCore
from pneusus_hil.daemon.frame_authentication import open_frame_authentication
from pneusus_hil.errors import ConfigError
from tests.estimation.replaced_update import ReplacedUpdate

CODEC = Codec.from_dbc()
KEY = SecOcKey(bytes.fromhex("000102030405060708090a0b0c0d0e0f"))
PERIOD_S = 0.002
EPOCH_S = 1_750_000_000.0
SENSOR_ID = CODEC.spec(SensorFrame).arbitration_id
SENSOR_AUTH_ID = 0x101


class Received:
    """A frame as the bus delivers it."""

    def __init__(self, arbitration_id: int, data: bytes) -> None:
        self.arbitration_id = arbitration_id
        self.data = data


class Wall:
    """The wall clock of corner and daemon (s since 1970), moved by the bench."""

    def __init__(self) -> None:
        self.t_s = EPOCH_S

    def __call__(self) -> float:
        return self.t_s


class Bench:
    """A genuine corner (packer and, when secured, a stream sender) feeding a daemon core.

    ``seen`` records every (body, wheel) sample the core's estimator receives. The corner's
    body height is a ramp (10 um per period), so a replayed sample is always a step back.
    """

    def __init__(self, secured: bool = True, verifier: StreamVerifier | None = None,
                 wall: Wall | None = None) -> None:
        self.wall = wall or Wall()
        self.sender = StreamSender.for_frame(CODEC, SensorFrame, KEY, self.wall)
        if secured and verifier is None:
            verifier = StreamVerifier.for_frame(CODEC, SensorFrame, KEY, wall_clock=self.wall)
        self.core = DaemonCore(CoreSettings(controller="passive", rate_hz=1.0 / PERIOD_S),
                               CODEC, sensor_verifier=verifier)
        self.secured = secured
        self.packer = FramePacker(CODEC)
        self.k = 0
        self.seen: list[tuple[float, float]] = []
        self.sent: list[tuple[float, float]] = []
        self.states: list[DaemonState] = []
        update = self.core.estimator.update

        def spy(body_m: float, wheel_m: float, dt_s: float, **options: float):
            if not math.isnan(body_m):
                self.seen.append((body_m, wheel_m))
            return update(body_m, wheel_m, dt_s, **options)

        self.core.estimator = ReplacedUpdate(self.core.estimator, spy)  # type: ignore[assignment]

    @property
    def t_s(self) -> float:
        return self.k * PERIOD_S

    def genuine(self) -> list[Received]:
        """The corner's frames of this period: the sensor frame and, secured, its MAC frame."""
        message = self.packer.pack(SensorFrame(1e-5 * self.k - 0.05, 0.001, 1000.0))
        self.sent.append(tuple(CODEC.decode_message(message).__dict__[name]  # type: ignore[misc]
                               for name in ("body_height_m", "wheel_height_m")))
        frames = [Received(SENSOR_ID, bytes(message.data))]
        if self.secured:
            authentication = self.sender.authenticate(message.data)
            frames.append(Received(SENSOR_AUTH_ID, CODEC.encode(authentication)))
        return frames

    def period(self, frames: list[Received]) -> list:
        out = []
        if self.k:  # the service wakes up at the core's deadline between two frames
            out += self.core.iterate(self.t_s - 0.25 * PERIOD_S)
        for frame in frames:
            out += self.core.iterate(self.t_s, frame)
        out += self.core.iterate(self.t_s)
        self.states.append(self.core.state)
        self.k += 1
        self.wall.t_s += PERIOD_S
        return out

    def until_active(self) -> None:
        for _ in range(500):
            self.period(self.genuine())
            if self.core.state is DaemonState.ACTIVE:
                return
        raise AssertionError("the core never became ACTIVE")


def record(bench: Bench, periods: int) -> list[list[Received]]:
    """Run ``periods`` genuine periods and return what went on the bus (an attacker's log)."""
    log = []
    for _ in range(periods):
        frames = bench.genuine()
        log.append(frames)
        bench.period(frames)
    return log


# --- replay ---------------------------------------------------------------------------------


def test_replayed_sensor_frames_never_reach_the_controller() -> None:
    bench = Bench()
    bench.until_active()
    log = record(bench, 250)
    rng = random.Random(4)
    replayed = 0
    for _ in range(750):  # a third client replays 2 recorded periods around every genuine one
        old, older = rng.choice(log), rng.choice(log)
        bench.period([*old, *bench.genuine(), *older])
        replayed += len(old) // 2 + len(older) // 2
    assert bench.seen == bench.sent  # every genuine sample once, in order, nothing else
    assert all(b > a for (a, _), (b, _) in itertools.pairwise(bench.seen))
    counts = bench.core.sensor_verifier.counts
    assert counts.accepted == len(bench.sent) and counts.stale == replayed == 1500
    assert set(bench.states[-1000:]) == {DaemonState.ACTIVE}


def test_without_authentication_replayed_frames_do_reach_the_controller() -> None:
    """The measured issue, for contrast: E2E's 4-bit counter re-synchronises onto a replay."""
    bench = Bench(secured=False)
    bench.until_active()
    log = record(bench, 250)
    rng = random.Random(4)
    for _ in range(750):
        bench.period([*rng.choice(log), *bench.genuine(), *rng.choice(log)])
    steps_back = sum(b < a for (a, _), (b, _) in itertools.pairwise(bench.seen))
    assert steps_back > 100  # replayed samples went to the estimator


def test_a_replay_after_the_corner_went_silent_is_never_accepted() -> None:
    bench = Bench()
    bench.until_active()
    log = record(bench, 500)
    seen = len(bench.seen)
    for frames in log:  # the whole recording again, at the original rate
        bench.period(frames)
    assert len(bench.seen) == seen
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.sensor_verifier.counts.stale == 500


# --- injection ------------------------------------------------------------------------------


def test_injected_sensor_frames_never_reach_the_controller_nor_disturb_it() -> None:
    bench = Bench()
    bench.until_active()
    forger = FramePacker(CODEC)  # the attacker knows the DBC and E2E, not the key
    rng = random.Random(5)
    injected = 0
    for _ in range(1000):
        fake = forger.pack(SensorFrame(0.1 * rng.uniform(-1, 1), 0.0, 0.0))
        frames = bench.genuine()
        frames[1:1] = [Received(SENSOR_ID, bytes(fake.data)),
                       Received(SENSOR_ID, rng.randbytes(8))]
        frames += [Received(SENSOR_AUTH_ID, rng.randbytes(8)),
                   Received(SENSOR_ID, bytes(fake.data)),
                   Received(SENSOR_AUTH_ID, rng.randbytes(8))]
        bench.period(frames)
        injected += 5
    assert bench.seen[-1000:] == bench.sent[-1000:]
    assert len(bench.seen) == len(bench.sent)
    assert set(bench.states[-1000:]) == {DaemonState.ACTIVE}  # nothing moved the receive state
    health = bench.core.monitor.counts(SensorFrame)
    assert health.failures == 0 and health.accepted == len(bench.sent)
    assert bench.core.sensor_verifier.counts.forged == 2000


def test_without_authentication_injected_frames_reach_it_or_make_it_unhealthy() -> None:
    bench = Bench(secured=False)
    bench.until_active()
    forger = FramePacker(CODEC)
    rng = random.Random(5)
    for _ in range(200):
        fake = forger.pack(SensorFrame(0.1 * rng.uniform(-1, 1), 0.0, 0.0))
        bench.period([*bench.genuine(), Received(SENSOR_ID, bytes(fake.data)),
                      Received(SENSOR_ID, rng.randbytes(8))])
    assert len(bench.seen) > len(bench.sent) or DaemonState.SAFE in bench.states


def test_unauthenticated_genuine_frames_alone_never_engage() -> None:
    """A corner that does not send MAC frames: the secured daemon never runs a period on it."""
    bench = Bench()
    bench.secured = False
    for _ in range(300):
        bench.period(bench.genuine())
    assert bench.seen == [] and bench.core.state is not DaemonState.ACTIVE


def test_lost_sensor_frames_are_bridged_and_the_next_is_accepted() -> None:
    bench = Bench()
    bench.until_active()
    for index in range(600):
        frames = bench.genuine()
        bench.period([] if index % 25 == 0 else frames)  # every 25th pair is lost
    assert set(bench.states[-600:]) == {DaemonState.ACTIVE}
    assert bench.core.counters.held_periods == 24


def test_a_late_sensor_frame_waits_for_its_mac_frame_instead_of_a_bridged_period() -> None:
    """Half a period for the MAC frame: a late pair runs one period, not a bridged one plus
    the real one (which would run the controller's time ahead of the plant)."""
    bench = Bench()
    bench.until_active()
    data, authentication = bench.genuine()
    late_s = bench.t_s + 0.7 * PERIOD_S  # 1.7 periods after the last one
    bench.core.iterate(late_s, data)
    out = bench.core.iterate(late_s + 0.2 * PERIOD_S, authentication)
    assert [type(frame) for frame in out].count(ValveCommandFrame) == 1
    assert bench.core.counters.held_periods == 0
    # A sensor frame whose MAC frame never comes: bridged once half a period has passed.
    data, _ = bench.genuine()
    bench.core.iterate(late_s + 1.8 * PERIOD_S, data)  # late again: 1.6 periods
    assert bench.core.counters.held_periods == 0
    bench.core.iterate(late_s + 2.35 * PERIOD_S)
    assert bench.core.counters.held_periods == 1


def test_injected_sensor_frames_cannot_postpone_the_timeout_to_safe() -> None:
    bench = Bench()
    bench.until_active()
    rng = random.Random(6)
    t_s = bench.t_s
    for step in range(1, 20):  # the corner is gone; an attacker sends a frame every 0.4 P
        bench.core.iterate(t_s + 0.4 * step * PERIOD_S, Received(SENSOR_ID, rng.randbytes(8)))
    assert bench.core.state is DaemonState.SAFE
    assert bench.core.counters.held_periods <= 2


def test_a_malformed_mac_frame_is_counted_and_changes_nothing() -> None:
    bench = Bench()
    bench.until_active()
    frames = bench.genuine()
    bench.period([frames[0], Received(SENSOR_AUTH_ID, b"\x00" * 7), frames[1]])
    assert bench.core.sensor_verifier.counts.forged == 1
    assert bench.seen == bench.sent and bench.core.state is DaemonState.ACTIVE


# --- restart ----------------------------------------------------------------------------------


def _security(tmp_path: Path, **options: object) -> SecuritySettings:
    key = tmp_path / "frames.key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    table = {"key_path": "frames.key", "freshness_path": "request.json",
             "frame_freshness_path": "sensor.json", **options}
    return daemon_config_from_mapping({"security": table}, base=tmp_path).security


KEY_HEX = "000102030405060708090a0b0c0d0e0f\n"


def test_after_a_daemon_restart_recorded_frames_stay_rejected_and_the_corner_is_accepted(
    tmp_path: Path,
) -> None:
    settings = _security(tmp_path, authenticate_sensor_frames=True)
    wall = Wall()
    frames = open_frame_authentication(settings, CODEC, wall_clock=wall)
    first = Bench(verifier=frames.sensor_verifier, wall=wall)
    first.until_active()
    log = record(first, 1000)
    assert frames.store is not None and frames.store.saved_value is not None
    # The daemon process dies; 1.5 s later a new one starts from the stored lease.
    wall.t_s += 1.5
    second_frames = open_frame_authentication(settings, CODEC, wall_clock=wall)
    second = Bench(verifier=second_frames.sensor_verifier, wall=wall)
    second.sender = first.sender  # the same corner keeps sending
    for recorded in log:  # an attacker replays everything recorded before the restart
        second.period(recorded)
    assert second.seen == [] and second.core.sensor_verifier.counts.stale == 1000
    second.until_active()  # and the genuine corner is accepted at once
    assert second.seen == second.sent


def test_the_security_options_are_validated(tmp_path: Path) -> None:
    settings = _security(tmp_path, authenticate_sensor_frames=True,
                         authenticate_valve_commands=True)
    assert settings.authenticate_sensor_frames and settings.authenticate_valve_commands
    assert settings.frame_freshness_path == tmp_path / "sensor.json"
    default = daemon_config_from_mapping({}).security
    assert not (default.authenticate_sensor_frames or default.authenticate_valve_commands)
    assert open_frame_authentication(default, CODEC).sensor_verifier is None
    for table, field in [
        ({"authenticate_sensor_frames": True}, "security.authenticate_sensor_frames"),
        ({"authenticate_valve_commands": True}, "security.authenticate_valve_commands"),
        ({"key_path": "k", "freshness_path": "f", "authenticate_sensor_frames": True},
         "security.frame_freshness_path"),
        ({"key_path": "k", "freshness_path": "f", "frame_freshness_path": "f"},
         "security.frame_freshness_path"),
        ({"authenticate_sensor_frames": 1}, "security.authenticate_sensor_frames"),
    ]:
        with pytest.raises(ConfigError) as error:
            daemon_config_from_mapping({"security": table}, base=tmp_path)
        assert error.value.field == field


def test_a_world_readable_key_stops_the_frame_authentication(tmp_path: Path) -> None:
    settings = _security(tmp_path, authenticate_valve_commands=True)
    (tmp_path / "frames.key").chmod(0o644)
    with pytest.raises(ConfigError, match="accessible to its group or to other users"):
        open_frame_authentication(settings, CODEC)


# --- commands ---------------------------------------------------------------------------------


def test_every_command_is_followed_by_its_mac_frame_which_the_corner_verifies() -> None:
    bench = Bench()
    clock = bench.wall
    bench.core.command_sender = StreamSender.for_frame(CODEC, ValveCommandFrame, KEY, clock)
    corner = StreamVerifier.for_frame(CODEC, ValveCommandFrame, KEY, wall_clock=clock)
    packer = FramePacker(CODEC)  # the service's packer: counter and CRC after the MAC
    commands = 0
    for index in range(300):
        out = bench.period(bench.genuine() if index % 50 else [])  # watchdog periods too
        kinds = [type(frame) for frame in out]
        for position, kind in enumerate(kinds):
            if kind is ValveCommandFrame:
                assert kinds[position + 1] is CommandAuthenticationFrame
                commands += 1
        for frame in out:
            message = packer.pack(frame)
            if isinstance(frame, ValveCommandFrame):
                corner.on_data(message.data)
            elif isinstance(frame, CommandAuthenticationFrame):
                assert corner.verify(frame.freshness_value, frame.authenticator) is not None
    assert commands > 250 and corner.counts.accepted == commands
