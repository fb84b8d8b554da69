"""The key file and the persisted freshness of the supervisor-request authentication.

The only module of the request authentication that touches files; the checks themselves are
pure (:mod:`pneusus_hil.can.secoc`).

Key file (``[security] key_path``): the 16-byte AES-128 key, either as 32 hexadecimal digits
(surrounding whitespace ignored) or as 16 raw bytes. Make one with::

    python3 -c "import secrets; print(secrets.token_hex(16))" > /etc/pneusus-hil/request.key
    chmod 600 /etc/pneusus-hil/request.key

The daemon refuses to start, with one line naming the file, when the key file is not a regular
file or grants any permission to its group or to other users (mode bits 0o077: someone else
could read or replace the key); 0600 and 0400 are accepted.

Freshness file (``[security] freshness_path``): the latest accepted freshness value and the
fingerprint of the key it belongs to, as JSON, rewritten atomically (temporary file and
``os.replace``) after every accepted request. A file of another key counts as none (a new key
starts at 0); a file that cannot be read is an error, because starting from 0 under the same
key would let old requests be replayed. It is not fsync'ed per request (a write must not stall
the control loop): after a power loss it may be one write behind, which re-opens only the
requests accepted just before the loss.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from pneusus_hil.can.codec import Codec
from pneusus_hil.can.freshness_store import FreshnessFile
from pneusus_hil.can.secoc import (
    KEY_LENGTH_BYTES,
    MAXIMUM_FRESHNESS_VALUE,
    RequestVerifier,
    SecOcKey,
)
from pneusus_hil.daemon.config import SecuritySettings
from pneusus_hil.errors import ConfigError

KEY_FIELD = "security.key_path"
FRESHNESS_FIELD = "security.freshness_path"
_MAXIMUM_KEY_FILE_BYTES = 256


def load_key(path: Path, source: str | None = None) -> SecOcKey:
    """Read the key file ``path`` after checking its type and permissions (see the module)."""
    try:
        descriptor = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise ConfigError(KEY_FIELD, str(path), "no such key file", source) from None
    except OSError as error:
        raise ConfigError(KEY_FIELD, str(path), f"cannot open the key file ({error.strerror})",
                          source) from None
    try:
        status = os.fstat(descriptor)
        _check_permissions(path, status, source)
        raw = os.read(descriptor, _MAXIMUM_KEY_FILE_BYTES + 1)
    finally:
        os.close(descriptor)
    return SecOcKey(_key_material(path, raw, source))


def _check_permissions(path: Path, status: os.stat_result, source: str | None) -> None:
    mode = stat.S_IMODE(status.st_mode)
    if not stat.S_ISREG(status.st_mode):
        raise ConfigError(KEY_FIELD, str(path), "the key must be a regular file", source)
    if mode & 0o077:
        raise ConfigError(KEY_FIELD, str(path),
                          f"the key file is accessible to its group or to other users (mode "
                          f"{mode:04o}); run chmod 600 on it", source)


def _key_material(path: Path, raw: bytes, source: str | None) -> bytes:
    if len(raw) == KEY_LENGTH_BYTES:
        return raw
    try:
        text = raw.decode("ascii").strip()
        material = bytes.fromhex(text)
    except (UnicodeDecodeError, ValueError):
        material = b""
    if len(material) != KEY_LENGTH_BYTES:
        raise ConfigError(KEY_FIELD, str(path),
                          f"the key file must hold {2 * KEY_LENGTH_BYTES} hex digits or "
                          f"{KEY_LENGTH_BYTES} raw bytes", source)
    return material


class FreshnessStore(FreshnessFile):
    """The latest accepted freshness value of one key, in the file ``path`` (no stream; saving
    raises OSError when the file cannot be written: :mod:`pneusus_hil.daemon.resilient_io`
    turns that into refused requests)."""

    def __init__(self, path: Path, key_id: str, source: str | None = None) -> None:
        super().__init__(path, key_id, None, MAXIMUM_FRESHNESS_VALUE, FRESHNESS_FIELD, source)

    def save(self, value: int) -> None:
        """Store ``value`` atomically (skipped when it is the value already stored)."""
        self.write(value)


def open_request_verifier(
    settings: SecuritySettings, codec: Codec, source: str | None = None
) -> tuple[RequestVerifier | None, FreshnessStore | None]:
    """The verifier and its freshness store from ``[security]``; ``(None, None)`` without a key.

    Raises :class:`ConfigError` (one line) for a key file that is missing, malformed or
    accessible to others, and for an unreadable freshness file: the daemon does not start.
    """
    if settings.key_path is None:
        return None, None
    assert settings.freshness_path is not None  # the configuration requires it with a key
    key = load_key(settings.key_path, source)
    store = FreshnessStore(settings.freshness_path, key.key_id, source)
    verifier = RequestVerifier(codec, key, store.load(), settings.verify_attempts)
    return verifier, store
