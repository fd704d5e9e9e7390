"""The prototypes the decoders fold: the half cylinder is the official DeepSoRo code's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softprop_data.models.prototypes import HALF_CYLINDER_HEIGHT, HALF_CYLINDER_RADIUS, make_prototype


def official_half_cylinder(side: int = 100) -> np.ndarray:
    """``prototype_half_cylinder`` of ai4ce/DeepSoRo's model.py, in numpy (y the axis, the half at z <= 0)."""
    theta = -np.arange(side) / side * np.pi
    y = np.repeat(np.arange(side) / side - 0.5, side)
    return np.stack([0.25 * np.cos(np.tile(theta, side)), y, 0.25 * np.sin(np.tile(theta, side))], axis=1)


@pytest.mark.parametrize("count", [4, 900, 10_000, 1024, 37])
def test_the_half_cylinder_has_radius_a_quarter_heights_of_one_and_half_a_turn(count: int) -> None:
    cylinder = make_prototype("half-cylinder", count).astype(np.float64)
    assert cylinder.shape == (count, 3)
    x, y, z = cylinder.T
    radius = np.hypot(x, z)  # from the y axis
    np.testing.assert_allclose(radius, 0.25, rtol=1e-6)
    assert HALF_CYLINDER_RADIUS == 0.25 and HALF_CYLINDER_HEIGHT == (-0.5, 0.5)
    assert y.min() == pytest.approx(-0.5) and y.max() == pytest.approx(0.5)
    assert np.all(z <= 1e-7)  # one half: the -z side, as in the official code
    angle = np.arccos(np.clip(x / radius, -1.0, 1.0))  # 0 at +x, pi at -x, through -z
    assert angle.min() == pytest.approx(0.0, abs=1e-6) and angle.max() == pytest.approx(math.pi, abs=1e-6)


def test_the_half_cylinder_is_a_100_by_100_lattice_at_10000_points() -> None:
    cylinder = make_prototype("half-cylinder", 10_000)
    assert len(np.unique(cylinder[:, 1])) == 100
    assert len(np.unique(np.round(np.arctan2(cylinder[:, 2], cylinder[:, 0]), 5))) in (100, 101)  # -pi may read +pi
    assert len(np.unique(np.round(cylinder, 6), axis=0)) == 10_000


def test_the_half_cylinder_covers_the_official_one() -> None:
    """Ours and the official 100 x 100 half cylinder are within one lattice cell of each other, each way
    (the official one stops one step short of the far height and angle; ours includes both ends)."""
    ours, theirs = make_prototype("half-cylinder", 10_000).astype(np.float64), official_half_cylinder()
    cell = 1.01 * math.hypot(1.0 / 100, 0.25 * math.pi / 100)  # the official step in height and along the arc
    for a, b in ((ours, theirs), (theirs, ours)):
        distances = np.empty(len(a))
        for start in range(0, len(a), 1000):
            block = a[start : start + 1000]
            distances[start : start + 1000] = np.sqrt(((block[:, None, :] - b[None]) ** 2).sum(axis=2)).min(axis=1)
        assert distances.max() <= cell


def test_the_half_cylinder_is_deterministic_and_float32() -> None:
    first, second = make_prototype("half-cylinder", 1024), make_prototype("half-cylinder", 1024)
    assert first.dtype == np.float32 and first.flags.c_contiguous
    np.testing.assert_array_equal(first, second)


def test_an_unknown_prototype_or_an_empty_one_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown prototype"):
        make_prototype("cube", 10)
    with pytest.raises(ValueError, match="at least one point"):
        make_prototype("half-cylinder", 0)
    with pytest.raises(ValueError, match="needs the dataset's body"):
        make_prototype("body", 10)
