"""What a telemetry stream is: its layout, rate and recording (shared by the loop's channel and
the logger process), and the recording ids that let two processes share one recording."""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass

from pneusus_hil.errors import ConfigError
from pneusus_hil.telemetry.layout import APPLICATION_ID, LAYOUTS

_RECORDING_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


@dataclass(frozen=True)
class StreamSettings:
    """What the logger process logs and into which recording.

    Attributes:
        source: the layout, ``"daemon"`` or ``"emulator"`` (:data:`layout.LAYOUTS`).
        rate_hz: control rate (sets the quarter car's display decimation), Hz.
        recording_id: Rerun recording id; processes with the same id share one recording.
        send_blueprint: send the blueprint (one process of a recording does).
        application_id: Rerun application id.
    """

    source: str
    rate_hz: float
    recording_id: str
    send_blueprint: bool = False
    application_id: str = APPLICATION_ID

    def __post_init__(self) -> None:
        if self.source not in LAYOUTS:
            raise ValueError(f"unknown telemetry source {self.source!r}")


def new_recording_id() -> str:
    """A fresh recording id (a UUID4); pass the same one to every process of a run."""
    return str(uuid.uuid4())


def checked_recording_id(option: str, text: str) -> str:
    """``text`` if it is a usable recording id (1-64 of A-Z a-z 0-9 - _), else a ConfigError."""
    if not _RECORDING_ID.match(text):
        raise ConfigError(option, text, "1 to 64 letters, digits, '-' or '_' (e.g. a UUID)")
    return text
