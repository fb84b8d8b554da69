"""The stored freshness lease of one authenticated stream (a receiver's restart point).

A :class:`~pneusus_hil.can.secoc.StreamVerifier` calls :meth:`StreamFreshnessStore.save` before
it accepts a freshness value beyond the stored one, with a lease 1 s (of freshness ticks) ahead,
so at most one write a second; after a restart it starts from :meth:`StreamFreshnessStore.load`
and every frame it accepted before stays rejected (:mod:`pneusus_hil.can.secoc`, "Freshness of
a 500 Hz stream").

File: JSON ``{"key_id": ..., "stream": ..., "freshness_value": ...}``, rewritten atomically (a
temporary file in the same directory, mode 0600, then ``os.replace``). It is not fsync'ed (a
write must not stall the control loop): after a power loss it may be one lease behind, which
re-opens at most the frames of the second before the loss. A file of another key counts as none
(a new key starts at 0); a file of another stream, or one that cannot be read or parsed, is a
:class:`~pneusus_hil.errors.ConfigError`: starting from 0 under the same key would let recorded
frames be replayed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from pneusus_hil.errors import ConfigError

MAXIMUM_VALUE = (1 << 64) - 1
"""Stream freshness values are 64-bit."""


class StreamFreshnessStore:
    """The lease of the stream ``stream`` (e.g. ``"CornerSensor"``) under the key ``key_id``.

    Args:
        path: the JSON file.
        key_id: the public fingerprint of the key (:attr:`SecOcKey.key_id`).
        stream: the name of the data frame of the stream.
        field: the configuration field that named ``path`` (for error messages).
        source: the configuration file (for error messages).
    """

    def __init__(self, path: Path, key_id: str, stream: str,
                 field: str = "security.frame_freshness_path", source: str | None = None) -> None:
        self.path = Path(path)
        self.key_id = key_id
        self.stream = stream
        self._field = field
        self._source = source
        self.saved_value: int | None = None
        self.failed_writes = 0

    def load(self) -> int:
        """The stored lease of this key and stream; 0 when there is none (no file, other key)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return 0
        except OSError as error:
            raise self._error(f"cannot read it ({error.strerror})") from None
        try:
            content = json.loads(text)
            key_id, stream = content["key_id"], content["stream"]
            value = content["freshness_value"]
        except (ValueError, TypeError, KeyError):
            raise self._error("not a stream freshness file; delete it only together with a key "
                              "change") from None
        if key_id != self.key_id:
            return 0
        if stream != self.stream:
            raise self._error(f"holds the freshness of the stream {stream!r}, not "
                              f"{self.stream!r}: give every stream its own file")
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAXIMUM_VALUE:
            raise self._error(f"freshness_value {value!r} is not 0..2**64-1")
        self.saved_value = value
        return value

    def save(self, value: int) -> bool:
        """Store ``value`` atomically; False (and counted) when the file cannot be written."""
        if value == self.saved_value:
            return True
        temporary = self.path.with_name(f".{self.path.name}.tmp")
        content = json.dumps({"key_id": self.key_id, "stream": self.stream,
                              "freshness_value": int(value)})
        try:
            descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
                handle.write(content + "\n")
            os.replace(temporary, self.path)
        except OSError:
            self.failed_writes += 1
            return False
        self.saved_value = value
        return True

    def _error(self, allowed: str) -> ConfigError:
        return ConfigError(self._field, str(self.path), allowed, self._source)
