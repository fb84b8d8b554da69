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


class FreshnessFile:
    """One stored freshness value under the key ``key_id`` in the JSON file ``path`` (the
    format and the rules of the module docstring), shared by the stream leases and the
    daemon's supervisor-request store.

    Args:
        path: the JSON file.
        key_id: the public fingerprint of the key (:attr:`SecOcKey.key_id`).
        stream: the stream the file belongs to (stored and checked), or None for a file without
            a stream (the supervisor requests' store).
        maximum_value: the largest valid freshness value.
        field: the configuration field that named ``path`` (for error messages).
        source: the configuration file (for error messages).
        kind: what the file is called in the error for one that cannot be parsed.
        maximum_text: how the error spells ``maximum_value`` (default: its digits).
    """

    def __init__(self, path: Path, key_id: str, stream: str | None, maximum_value: int,
                 field: str, source: str | None = None, kind: str = "freshness file",
                 maximum_text: str | None = None) -> None:
        self.path = Path(path)
        self.key_id = key_id
        self.stream = stream
        self.maximum_value = maximum_value
        self._field = field
        self._source = source
        self._kind = kind
        self._maximum_text = maximum_text or str(maximum_value)
        self.saved_value: int | None = None

    def load(self) -> int:
        """The stored value of this key (and stream); 0 when there is none (no file, another
        key's)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return 0
        except OSError as error:
            raise self._error(f"cannot read it ({error.strerror})") from None
        try:
            content = json.loads(text)
            key_id, value = content["key_id"], content["freshness_value"]
            stream = content["stream"] if self.stream is not None else None
        except (ValueError, TypeError, KeyError):
            raise self._error(f"not a {self._kind}; delete it only together with a key "
                              "change") from None
        if key_id != self.key_id:
            return 0
        if stream != self.stream:
            raise self._error(f"holds the freshness of the stream {stream!r}, not "
                              f"{self.stream!r}: give every stream its own file")
        if isinstance(value, bool) or not isinstance(value, int) or not (
            0 <= value <= self.maximum_value
        ):
            raise self._error(f"freshness_value {value!r} is not 0..{self._maximum_text}")
        self.saved_value = value
        return value

    def write(self, value: int) -> None:
        """Store ``value`` atomically (skipped when it is the value already stored); raises
        OSError when the file cannot be written."""
        if value == self.saved_value:
            return
        record: dict[str, object] = {"key_id": self.key_id}
        if self.stream is not None:
            record["stream"] = self.stream
        record["freshness_value"] = int(value)
        temporary = self.path.with_name(f".{self.path.name}.tmp")
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")
        os.replace(temporary, self.path)
        self.saved_value = value

    def _error(self, allowed: str) -> ConfigError:
        return ConfigError(self._field, str(self.path), allowed, self._source)


class StreamFreshnessStore(FreshnessFile):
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
        super().__init__(path, key_id, stream, MAXIMUM_VALUE, field, source,
                         kind="stream freshness file", maximum_text="2**64-1")
        self.failed_writes = 0

    def save(self, value: int) -> bool:
        """Store ``value`` atomically; False (and counted) when the file cannot be written."""
        try:
            self.write(value)
        except OSError:
            self.failed_writes += 1
            return False
        return True
