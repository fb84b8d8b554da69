"""Gaussian radial-basis-function layer S(X) of eq. (20).

S_i(X) = exp(-sum_j ((X_j - xi_ij) / sigma_j)^2), i = 1..n. Each activation lies in (0, 1], so
S'S lies in (0, n]. Centres are spread over an operating box with a deterministic Halton
sequence (scipy.stats.qmc); the width of each axis is a fraction of that axis' range. The paper's
Table 3 "n = 20, xi = 0.01" cannot be one common centre; this spreading follows CONTROL_NOTES.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.stats import qmc


class GaussianLayer:
    """n Gaussian nodes over the box [low_j, high_j] of each input axis j.

    Args:
        low: lower corner of the operating box, one value per input (input units).
        high: upper corner of the operating box.
        node_count: n, the number of Gaussian nodes.
        width_fraction: sigma_j = width_fraction * (high_j - low_j).
    """

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        node_count: int = 20,
        width_fraction: float = 0.5,
    ) -> None:
        if len(low) != len(high) or not low:
            raise ValueError("low and high need the same, non-zero number of axes")
        if node_count < 1:
            raise ValueError("the RBF layer needs at least one node")
        if any(h <= lo for lo, h in zip(low, high, strict=True)) or width_fraction <= 0.0:
            raise ValueError("each axis needs high > low and the width fraction must be positive")
        dimension = len(low)
        unit = qmc.Halton(d=dimension, scramble=False).random(node_count + 1)[1:]
        centres = qmc.scale(unit, list(low), list(high))
        self.centres: list[tuple[float, ...]] = [tuple(float(v) for v in row) for row in centres]
        self.inverse_widths: tuple[float, ...] = tuple(
            1.0 / (width_fraction * (h - lo)) for lo, h in zip(low, high, strict=True)
        )
        self.node_count = node_count
        self.maximum_energy = max(self.energy(centre) for centre in self.centres)

    def activations(self, inputs: Sequence[float]) -> list[float]:
        """S(X): every node's activation in (0, 1]."""
        result = []
        for centre in self.centres:
            distance = 0.0
            for value, middle, inverse in zip(inputs, centre, self.inverse_widths, strict=True):
                scaled = (value - middle) * inverse
                distance += scaled * scaled
            result.append(math.exp(-distance))
        return result

    def energy(self, inputs: Sequence[float]) -> float:
        """S(X)'S(X), in (0, n]; the quantity the controller's adaptive terms use.

        The controller evaluates it twice a step, so the two- and three-input layers have their
        loop written out: the same operations in the same order as ``sum(a * a for a in
        self.activations(inputs))`` (the same float), about four times faster.
        """
        exp = math.exp
        total = 0.0
        if len(self.inverse_widths) == 2:
            x0, x1 = inputs
            w0, w1 = self.inverse_widths
            for c0, c1 in self.centres:
                a = (x0 - c0) * w0
                b = (x1 - c1) * w1
                activation = exp(-(a * a + b * b))
                total += activation * activation
            return total
        if len(self.inverse_widths) == 3:
            x0, x1, x2 = inputs
            w0, w1, w2 = self.inverse_widths
            for c0, c1, c2 in self.centres:
                a = (x0 - c0) * w0
                b = (x1 - c1) * w1
                c = (x2 - c2) * w2
                activation = exp(-(a * a + b * b + c * c))
                total += activation * activation
            return total
        return sum(a * a for a in self.activations(inputs))

    def extends(self, other: GaussianLayer) -> bool:
        """True if this layer is ``other`` with one more input axis: the same node count,
        each centre ``other``'s with one more coordinate, the same widths on the shared axes
        (then its scaled distances start with ``other``'s, float for float)."""
        shared = len(other.inverse_widths)
        return (
            len(self.inverse_widths) == shared + 1
            and self.inverse_widths[:shared] == other.inverse_widths
            and [centre[:shared] for centre in self.centres] == other.centres
        )

    def activation_array(self, inputs: np.ndarray) -> np.ndarray:
        """Vectorised S(X) for a batch of inputs of shape (m, dimension) -> (m, n)."""
        centres = np.asarray(self.centres)
        scaled = (inputs[:, None, :] - centres[None, :, :]) * np.asarray(self.inverse_widths)
        return np.exp(-np.sum(scaled * scaled, axis=2))


class NestedEnergies:
    """S'S of a two-input layer and of a three-input layer that extends it
    (:meth:`GaussianLayer.extends`), in one pass over the nodes.

    The outer layer's centres and widths on the first two axes are the inner layer's, so node
    i's two scaled distances a, b are shared: S_i(X2) = exp(-(a^2 + b^2)) and S_i(X3) =
    exp(-(a^2 + b^2 + c^2)), both layers' :meth:`GaussianLayer.energy` to the last bit (the
    same operations in the same order). The proposed controller's networks X2 = [x1, x2] and
    X3 = [x1, x2, x5] are such a pair (Halton centres over a box whose first two axes are
    X2's), and it needs both energies every step.

    An earlier form computed the 2 n exponents as one product with a matrix formed once, one
    ``numpy.exp`` and a second product (1.5 times faster than the loops in interpreted
    Python); compiled, the loop takes about half their time (1.7 against 3.1 us a call here),
    touches none of numpy's dispatch on a cold core, and gives the layers' own floats again
    instead of theirs to rounding.
    """

    def __init__(self, inner: GaussianLayer, outer: GaussianLayer) -> None:
        if len(inner.inverse_widths) != 2 or not outer.extends(inner):
            raise ValueError("the outer layer must extend the two-input inner layer by one axis")
        self._centres: list[tuple[float, float, float]] = [
            (centre[0], centre[1], centre[2]) for centre in outer.centres]
        w0, w1, w2 = outer.inverse_widths
        self._inverse_widths = (w0, w1, w2)

    def energies(self, x0: float, x1: float, x2: float) -> tuple[float, float]:
        """(S'S of the inner layer at (x0, x1), S'S of the outer layer at (x0, x1, x2))."""
        exp = math.exp
        w0, w1, w2 = self._inverse_widths
        inner = outer = 0.0
        for c0, c1, c2 in self._centres:
            a = (x0 - c0) * w0
            b = (x1 - c1) * w1
            c = (x2 - c2) * w2
            shared = a * a + b * b
            activation = exp(-shared)
            inner += activation * activation
            activation = exp(-(shared + c * c))
            outer += activation * activation
        return inner, outer
