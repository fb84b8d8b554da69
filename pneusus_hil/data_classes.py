"""The base of frozen data classes that pickle as their fields (the road and load profiles,
the controllers' nominal model and the sky-hook settings).

Compiled (:mod:`pneusus_hil.native`), they are native classes, so that the plant's period and
the controllers' steps read them at C speed; a native frozen data class cannot be unpickled
field by field, so :meth:`PickledByFields.__reduce__` rebuilds it from its constructor's fields
(validated again, the same object). From source it is an ordinary base class.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any


def reduce_by_fields(instance: Any) -> tuple[Any, tuple[Any, ...]]:
    """``__reduce__`` of a data class rebuilt as ``type(instance)(*fields)`` (its ``init``
    fields, in order): validated again, the same object."""
    return (type(instance), tuple(getattr(instance, field.name) for field in fields(instance)
                                  if field.init))


class PickledByFields:
    """Pickled as ``type(self)(*fields)`` (:func:`reduce_by_fields`)."""

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return reduce_by_fields(self)
