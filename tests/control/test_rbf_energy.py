"""The written-out S'S of the two- and three-input layers is the generic loop's float, and
so is the proposed controller's nested pair (one pass over the nodes for both layers)."""

from __future__ import annotations

import math
import random

import pytest

from pneusus_hil.control.rbf import GaussianLayer, NestedEnergies


@pytest.mark.parametrize("dimension", [1, 2, 3, 4])
def test_energy_is_exactly_the_sum_of_squared_activations(dimension: int) -> None:
    low = tuple(-1.0 - i for i in range(dimension))
    high = tuple(2.0 + i for i in range(dimension))
    layer = GaussianLayer(low, high, node_count=21, width_fraction=0.4)
    rng = random.Random(dimension)
    for _ in range(500):
        point = tuple(rng.uniform(2 * lo, 2 * hi) for lo, hi in zip(low, high, strict=True))
        assert layer.energy(point) == sum(a * a for a in layer.activations(point))
    far = (math.inf,) * dimension
    assert layer.energy(far) == 0.0
    assert math.isnan(layer.energy((math.nan,) * dimension))


def test_nested_energies_are_each_layers_own_float() -> None:
    """The proposed controller's two networks in one pass over the nodes: each layer's own
    energy to the last bit, in the box, around it and far out (infinite: 0; NaN: NaN)."""
    inner = GaussianLayer((-0.06, -0.6), (0.06, 0.6), node_count=20, width_fraction=0.5)
    outer = GaussianLayer((-0.06, -0.6, -15.0), (0.06, 0.6, 15.0), node_count=20,
                          width_fraction=0.5)
    assert outer.extends(inner) and not inner.extends(outer)
    pair = NestedEnergies(inner, outer)
    rng = random.Random(7)
    for _ in range(2000):
        x = (rng.uniform(-0.2, 0.2), rng.uniform(-2.0, 2.0), rng.uniform(-50.0, 50.0))
        assert pair.energies(*x) == (inner.energy(x[:2]), outer.energy(x))
    for far in ((1e6, 1e6, 1e6), (0.0, 0.0, 1e99), (0.0, 0.0, 1e200), (-1e155, 0.0, 0.0),
                (math.inf, 0.0, 0.0), (0.0, 0.0, -math.inf)):
        assert pair.energies(*far) == (inner.energy(far[:2]), outer.energy(far))
        assert pair.energies(*far)[1] == 0.0
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.nan)):
        assert math.isnan(pair.energies(*bad)[1])
    assert math.isnan(pair.energies(math.nan, 0.0, 0.0)[0])
    assert pair.energies(0.0, 0.0, math.nan)[0] == inner.energy((0.0, 0.0))


def test_nested_energies_need_a_layer_that_extends_the_other() -> None:
    inner = GaussianLayer((-1.0, -1.0), (1.0, 1.0), node_count=20)
    with pytest.raises(ValueError, match="extend"):
        NestedEnergies(inner, GaussianLayer((-1.0, -2.0, -1.0), (1.0, 2.0, 1.0), node_count=20))
    with pytest.raises(ValueError, match="extend"):
        NestedEnergies(inner, GaussianLayer((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), node_count=21))
