"""The written-out S'S of the two- and three-input layers is the generic loop's float."""

from __future__ import annotations

import math
import random

import pytest

from pneusus_hil.control.rbf import GaussianLayer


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
