"""The daemon's side of the authenticated sensor and valve-command streams, from ``[security]``.

The checks are pure (:class:`~pneusus_hil.can.secoc.StreamVerifier`,
:class:`~pneusus_hil.can.secoc.StreamSender`); this module loads the key (the request's
``key_path``, the same checks: :func:`pneusus_hil.daemon.authentication.load_key`) and the
sensor stream's freshness lease (``frame_freshness_path``,
:class:`~pneusus_hil.can.freshness_store.StreamFreshnessStore`), and hands the core its two
objects. The service wires them in with::

    frames = open_frame_authentication(config.security, codec, config.source)
    core = DaemonCore(settings, codec, verifier, frames.sensor_verifier, frames.command_sender)

Nothing else changes in the loop: the core buffers sensor frames until their authentication
frame, returns each command followed by its CommandAuthentication frame (packed and sent like
every other frame), and the verifier writes its lease through the store itself, at most once a
second, before it accepts a freshness value beyond the stored one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.can.freshness_store import StreamFreshnessStore
from pneusus_hil.can.secoc import StreamSender, StreamVerifier, WallClock
from pneusus_hil.daemon.authentication import load_key
from pneusus_hil.daemon.config import SecuritySettings

FIELD = "security.frame_freshness_path"


@dataclass(frozen=True)
class FrameAuthentication:
    """What :class:`~pneusus_hil.daemon.core.DaemonCore` takes; ``None`` where an option is off."""

    sensor_verifier: StreamVerifier | None = None
    command_sender: StreamSender | None = None
    store: StreamFreshnessStore | None = None
    """The sensor lease's file (``None`` without sensor authentication)."""


def open_frame_authentication(settings: SecuritySettings, codec: Codec, source: str | None = None,
                              wall_clock: WallClock = time.time) -> FrameAuthentication:
    """The stream objects that ``[security]`` asks for (both ``None`` by default).

    Raises :class:`~pneusus_hil.errors.ConfigError` (one line) for a key file that is missing,
    malformed or accessible to others, and for a freshness file that cannot be read or belongs
    to another stream: the daemon does not start.
    """
    if not (settings.authenticate_sensor_frames or settings.authenticate_valve_commands):
        return FrameAuthentication()
    assert settings.key_path is not None  # the configuration requires it with either option
    key = load_key(settings.key_path, source)
    sensor_verifier = store = None
    if settings.authenticate_sensor_frames:
        assert settings.frame_freshness_path is not None  # required with the option
        store = StreamFreshnessStore(settings.frame_freshness_path, key.key_id,
                                     codec.spec(SensorFrame).name, FIELD, source)
        sensor_verifier = StreamVerifier.for_frame(
            codec, SensorFrame, key, latest_freshness_value=store.load(), wall_clock=wall_clock,
            persist=store.save,
        )
    command_sender = None
    if settings.authenticate_valve_commands:
        command_sender = StreamSender.for_frame(codec, ValveCommandFrame, key, wall_clock)
    return FrameAuthentication(sensor_verifier, command_sender, store)
