"""Helpers to read validated values out of TOML tables.

Configuration objects in this project are frozen dataclasses. Their ``from_table`` constructors
use these helpers so that every error names the file, the field (dotted path), the value and the
allowed range, as a :class:`~pneusus_hil.errors.ConfigError`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from pneusus_hil.errors import ConfigError

T = TypeVar("T")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a file that is missing, not a file, unreadable, not UTF-8, malformed
    or nested too deeply for the parser is a one-line :class:`ConfigError` naming it."""
    file_path = Path(path)
    name = str(file_path)
    if file_path.is_dir():
        raise ConfigError("file", name, "a directory, not a TOML file")
    try:
        with file_path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError("file", name, "no such file") from None
    except UnicodeDecodeError as error:
        raise ConfigError("file", name, f"not UTF-8 text (byte 0x{error.object[error.start]:02x} "
                          f"at offset {error.start}); TOML files are UTF-8") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError("file", name, f"not valid TOML ({error})") from None
    except RecursionError:
        raise ConfigError("file", name, "nested too deeply to read (arrays or inline tables "
                          "inside each other)") from None
    except OSError as error:
        raise ConfigError("file", name, f"cannot read it ({error.strerror or error})") from None


def number(
    value: object,
    field: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
    source: str | None = None,
) -> float:
    """Check that ``value`` is a finite real number inside the given bounds and return it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(field, value, f"must be a number{_range_text(low, high)}", source)
    result = float(value)
    if not math.isfinite(result):
        raise ConfigError(field, value, f"must be finite{_range_text(low, high)}", source)
    too_low = low is not None and (result < low if low_inclusive else result <= low)
    too_high = high is not None and (result > high if high_inclusive else result >= high)
    if too_low or too_high:
        lower = "" if low is None else f"{'>=' if low_inclusive else '>'} {low:g}"
        upper = "" if high is None else f"{'<=' if high_inclusive else '<'} {high:g}"
        allowed = " and ".join(part for part in (lower, upper) if part)
        raise ConfigError(field, value, f"allowed: {allowed}", source)
    return result


def integer(
    value: object,
    field: str,
    *,
    low: int | None = None,
    high: int | None = None,
    source: str | None = None,
) -> int:
    """Check that ``value`` is an integer inside ``[low, high]`` and return it."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(field, value, f"must be an integer{_range_text(low, high)}", source)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(field, value, f"allowed: integer{_range_text(low, high)}", source)
    return value


def choice(value: object, field: str, allowed: tuple[str, ...], source: str | None = None) -> str:
    """Check that ``value`` is one of the ``allowed`` strings."""
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(field, value, f"allowed: {', '.join(allowed)}", source)
    return value


def text(value: object, field: str, source: str | None = None) -> str:
    """Check that ``value`` is a string."""
    if not isinstance(value, str):
        raise ConfigError(field, value, "must be a string", source)
    return value


def boolean(value: object, field: str, source: str | None = None) -> bool:
    """Check that ``value`` is a TOML boolean."""
    if not isinstance(value, bool):
        raise ConfigError(field, value, "must be true or false", source)
    return value


def table(value: object, field: str, source: str | None = None) -> Mapping[str, Any]:
    """Check that ``value`` is a TOML table."""
    if not isinstance(value, Mapping):
        raise ConfigError(field, value, "must be a table", source)
    return value


def reject_unknown_keys(
    values: Mapping[str, Any], known: set[str] | tuple[str, ...], prefix: str, source: str | None
) -> None:
    """Raise for the first key of ``values`` that is not in ``known`` (catches typos)."""
    for key in values:
        if key not in known:
            allowed = ", ".join(sorted(known))
            raise ConfigError(
                f"{prefix}{key}", values[key], f"unknown field; known: {allowed}", source
            )


def path_field(
    values: Mapping[str, Any], key: str, prefix: str, source: str | None, directory: Path
) -> Path | None:
    """The path in ``values[key]``, absolute or taken relative to ``directory`` (normalised);
    absent or "" is ``None``."""
    if key not in values:
        return None
    value = text(values[key], f"{prefix}{key}", source)
    if not value:
        return None
    if "\x00" in value:
        raise ConfigError(f"{prefix}{key}", value, "a file path (no NUL characters)", source)
    return Path(os.path.normpath(directory / value))


def replace_numbers(
    instance: T,
    values: Mapping[str, Any],
    prefix: str,
    source: str | None,
    bounds: Mapping[str, tuple[float | None, float | None]],
) -> T:
    """Return ``instance`` (a dataclass) with the numeric fields in ``values`` replaced.

    ``bounds`` gives the closed range ``(low, high)`` of every field that may be set; a field
    not in ``bounds`` is rejected as unknown. Integer-typed fields keep their type.
    """
    reject_unknown_keys(values, set(bounds), prefix, source)
    changes: dict[str, Any] = {}
    current = {field.name: getattr(instance, field.name) for field in dataclasses.fields(instance)}
    for key, raw in values.items():
        low, high = bounds[key]
        if isinstance(current[key], int) and not isinstance(current[key], bool):
            changes[key] = integer(
                raw,
                f"{prefix}{key}",
                low=None if low is None else int(low),
                high=None if high is None else int(high),
                source=source,
            )
        else:
            changes[key] = number(raw, f"{prefix}{key}", low=low, high=high, source=source)
    return dataclasses.replace(instance, **changes)


def _range_text(low: float | None, high: float | None) -> str:
    if low is None and high is None:
        return ""
    if low is None:
        return f" <= {_bound(high)}"
    if high is None:
        return f" >= {_bound(low)}"
    return f" in [{_bound(low)}, {_bound(high)}]"


def _bound(value: float | None) -> str:
    """An integer bound exactly (``2147483648``, not ``2.14748e+09``); a float as ``%g``."""
    if isinstance(value, int):
        return str(value)
    return f"{value:g}"
