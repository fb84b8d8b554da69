"""Exceptions of pneusus-hil.

Every error a user can cause (bad configuration, unknown names, unavailable interfaces) is a
:class:`PneususError`; the command line prints its message as one line and exits with code 2.
"""

from __future__ import annotations

MAXIMUM_SHOWN_CHARACTERS = 120
"""Longest value (or field) shown in an error message; a longer one is cut with an ellipsis
and its length, so that the line for a 50 MB value is still one short line."""


class PneususError(Exception):
    """Base of every error that is reported to the user as one line."""


class ConfigError(PneususError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    The message names the file (when known), the field, the value and what is allowed. Field
    and value are shown shortened (:func:`shortened`); the attributes keep them whole.
    """

    def __init__(
        self,
        field: str,
        value: object,
        allowed: str,
        source: str | None = None,
    ) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{shortened(field)} = {shortened(repr(value), value)}: "
                         f"{allowed}")

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, object, str, str | None]]:
        # The default pickles only the message and cannot rebuild the four arguments, so an
        # error raised in a worker process (``pneusus-hil suite --jobs 2``) would arrive as a
        # TypeError instead of its one line.
        return type(self), (self.field, self.value, self.allowed, self.source)


class InterfaceUnavailableError(PneususError):
    """A CAN interface cannot be opened; the message names it and the fix."""


def shortened(text: str, original: object | None = None) -> str:
    """``text`` itself when it has at most :data:`MAXIMUM_SHOWN_CHARACTERS` characters, else
    its beginning, ``...`` and the length of ``original`` (a string's characters; else of
    ``text``), e.g. ``'xxxx... (50000000 characters)``."""
    if len(text) <= MAXIMUM_SHOWN_CHARACTERS:
        return text
    length = len(original) if isinstance(original, str | bytes) else len(text)
    unit = "bytes" if isinstance(original, bytes) else "characters"
    return f"{text[:MAXIMUM_SHOWN_CHARACTERS]}... ({length} {unit})"
