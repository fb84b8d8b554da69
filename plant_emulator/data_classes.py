"""The base of the road and load profiles: frozen data classes that pickle as their fields.

Compiled (:mod:`pneusus_hil.native`), the profiles are native classes, so that the plant's
period calls them at C speed; a native frozen data class cannot be unpickled field by field, so
:meth:`PickledByFields.__reduce__` rebuilds it from its constructor's fields (validated again,
the same object). From source it is an ordinary base class.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any


class PickledByFields:
    """Pickled as ``type(self)(*fields)`` (the data class's ``init`` fields, in order)."""

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self), tuple(getattr(self, field.name)
                                  for field in fields(self)  # type: ignore[arg-type]
                                  if field.init))
