"""The corner's side of the authenticated streams: it signs sensor frames, verifies commands.

The counterpart of the daemon's ``[security] authenticate_sensor_frames`` and
``authenticate_valve_commands`` (:mod:`pneusus_hil.daemon.frame_authentication`), with the same
key file. :func:`open_emulator_streams` gives the two objects :class:`EmulatorCore` takes::

    settings = EmulatorFrameSecurity(key=load_key(path), freshness_path=Path("commands.json"))
    sender, verifier = open_emulator_streams(settings, codec)
    core = EmulatorCore(scenario, period_s, codec, sensor_sender=sender,
                        command_verifier=verifier)

A sender stores nothing (its freshness never lags the wall clock, see
:mod:`pneusus_hil.can.secoc`); the command verifier keeps its lease in ``freshness_path``
when one is given. Without it a restarted emulator starts from 0 and would, until the daemon's
first command arrives, accept a command recorded before the restart: give real corners a file.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.can.freshness_store import StreamFreshnessStore
from pneusus_hil.can.secoc import SecOcKey, StreamSender, StreamVerifier, WallClock


@dataclass(frozen=True)
class EmulatorFrameSecurity:
    """Which streams the emulator secures (both, by default, once a key is given).

    Attributes:
        key: the key shared with the daemon.
        authenticate_sensor_frames: send a SensorAuthentication frame after every sensor frame.
        verify_valve_commands: accept a command only with its CommandAuthentication frame.
        freshness_path: the command stream's freshness lease (``None``: kept in memory only).
        wall_clock: seconds since 1970 (injected in tests).
    """

    key: SecOcKey
    authenticate_sensor_frames: bool = True
    verify_valve_commands: bool = True
    freshness_path: Path | None = None
    wall_clock: WallClock = time.time


def open_emulator_streams(settings: EmulatorFrameSecurity, codec: Codec,
                          ) -> tuple[StreamSender | None, StreamVerifier | None]:
    """The sensor sender and the command verifier (``None`` where an option is off).

    Raises :class:`~pneusus_hil.errors.ConfigError` for a freshness file that cannot be read
    or belongs to another stream.
    """
    sender = None
    if settings.authenticate_sensor_frames:
        sender = StreamSender.for_frame(codec, SensorFrame, settings.key, settings.wall_clock)
    verifier = None
    if settings.verify_valve_commands:
        latest, persist = 0, None
        if settings.freshness_path is not None:
            store = StreamFreshnessStore(settings.freshness_path, settings.key.key_id,
                                         codec.spec(ValveCommandFrame).name, "freshness_path")
            latest, persist = store.load(), store.save
        verifier = StreamVerifier.for_frame(codec, ValveCommandFrame, settings.key,
                                            latest_freshness_value=latest,
                                            wall_clock=settings.wall_clock, persist=persist)
    return sender, verifier
