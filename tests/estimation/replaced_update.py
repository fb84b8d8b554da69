"""A model-based estimator whose ``update`` a test replaces: the estimator is a compiled
(native) class, whose methods cannot be replaced on an instance, so tests put this proxy where
the daemon core keeps its estimator."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class ReplacedUpdate:
    """``inner`` with ``update`` replaced by ``update``; everything else is ``inner``'s."""

    def __init__(self, inner: object, update: Callable[..., Any]) -> None:
        self.inner, self.update = inner, update

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)
