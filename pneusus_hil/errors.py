"""Exceptions of pneusus-hil.

Every error a user can cause (bad configuration, unknown names, unavailable interfaces) is a
:class:`PneususError`; the command line prints its message as one line and exits with code 2.
"""

from __future__ import annotations


class PneususError(Exception):
    """Base of every error that is reported to the user as one line."""


class ConfigError(PneususError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    The message names the file (when known), the field, the value and what is allowed.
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
        super().__init__(f"{where}{field} = {value!r}: {allowed}")


class InterfaceUnavailableError(PneususError):
    """A CAN interface cannot be opened; the message names it and the fix."""
