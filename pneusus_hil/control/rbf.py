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


_EXPANSION_LIMIT = 1e100
"""|x_j| below which NestedEnergies uses its expanded form (x_j^2 stays finite)."""


class NestedEnergies:
    """S'S of a two-input layer and of a three-input layer that extends it
    (:meth:`GaussianLayer.extends`), both in four array operations.

    Node i's squared activation is S_i^2 = exp(-2 sum_j w_j^2 (x_j - c_ij)^2), and the
    exponent, expanded, is linear in v = (x_j, x_j^2, 1): sum_j (4 w_j^2 c_ij x_j - 2 w_j^2
    x_j^2 - 2 w_j^2 c_ij^2). So the 2 n exponents of both layers (the inner layer's on its
    two axes, the outer's on three) are one product M v with M formed once here, one
    ``numpy.exp``, and one product with a 2 x 2n matrix of ones sums each layer's half: the
    energies of :meth:`GaussianLayer.energy`, to rounding (tested within 1e-12 relative),
    about 1.5 times faster than the loop over the nodes in Python. An input beyond 1e100 in
    magnitude or not a number takes the layers' own loops (an infinite input gives 0, NaN gives
    NaN, as there). The proposed controller's networks X2 = [x1, x2] and X3 = [x1, x2, x5]
    are such a pair (Halton centres over a box whose first two axes are X2's), and it needs
    both energies every step.
    """

    def __init__(self, inner: GaussianLayer, outer: GaussianLayer) -> None:
        if len(inner.inverse_widths) != 2 or not outer.extends(inner):
            raise ValueError("the outer layer must extend the two-input inner layer by one axis")
        self.inner = inner
        self.outer = outer
        nodes = outer.node_count
        centres = np.asarray(outer.centres)
        weights = 2.0 * np.asarray(outer.inverse_widths) ** 2  # 2 w_j^2
        # Rows 0..n-1: the inner layer (axes 0 and 1); rows n..2n-1: the outer (all three).
        # Columns: x_0..x_2, x_0^2..x_2^2, 1.
        self._exponents = np.zeros((2 * nodes, 7))
        for row, axes in ((slice(0, nodes), 2), (slice(nodes, 2 * nodes), 3)):
            for axis in range(axes):
                self._exponents[row, axis] = 2.0 * weights[axis] * centres[:, axis]
                self._exponents[row, 3 + axis] = -weights[axis]
                self._exponents[row, 6] -= weights[axis] * centres[:, axis] ** 2
        self._sums = np.zeros((2, 2 * nodes))
        self._sums[0, :nodes] = 1.0
        self._sums[1, nodes:] = 1.0
        self._inputs = np.ones(7)
        self._squared_activations = np.empty(2 * nodes)

    def energies(self, x0: float, x1: float, x2: float) -> tuple[float, float]:
        """(S'S of the inner layer at (x0, x1), S'S of the outer layer at (x0, x1, x2))."""
        limit = _EXPANSION_LIMIT
        if not (-limit < x0 < limit and -limit < x1 < limit and -limit < x2 < limit):
            # Far out (every energy is 0 there) or not a number: the loops, whose x^2 is
            # never inf and whose zero terms never meet it (0 inf is NaN in the product).
            return self.inner.energy((x0, x1)), self.outer.energy((x0, x1, x2))
        inputs = self._inputs
        inputs[0], inputs[1], inputs[2] = x0, x1, x2
        inputs[3], inputs[4], inputs[5] = x0 * x0, x1 * x1, x2 * x2
        squared = self._squared_activations
        np.dot(self._exponents, inputs, out=squared)
        np.exp(squared, out=squared)
        inner, outer = np.dot(self._sums, squared).tolist()
        return inner, outer
