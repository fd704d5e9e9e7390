"""The compiled grid search gives pykdtree's squared neighbour distances bit for bit (outlier_mask relies on it)."""

from __future__ import annotations

import numpy as np
import pytest
from pykdtree.kdtree import KDTree

from softprop_data.capture.cleaning import outlier_mask
from softprop_data.capture.knn_kernel import NeighbourGrid


def _clouds() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    u, v = np.meshgrid(np.arange(80.0), np.arange(60.0))
    z = np.round(800.0 + 40.0 * np.sin(u / 9.0) + 3.0 * rng.standard_normal(u.shape))  # a depth image, mm steps
    image = np.column_stack([(u.ravel() - 40.0) * z.ravel() / 300.0, (v.ravel() - 30.0) * z.ravel() / 300.0, z.ravel()])
    return [
        image,
        rng.random((500, 3)),
        rng.normal(size=(3000, 3)) * [1.0, 1.0, 1e-3],  # a thin slab
        np.round(rng.random((2000, 3)) * 5.0),  # many exact ties and duplicates
        np.zeros((30, 3)),  # all the same point
        np.concatenate([rng.random((100, 3)), rng.random((100, 3)) + 1e6]),  # two far clusters
        rng.random((50, 3)) * [1.0, 0.0, 0.0],  # a line
        rng.random((21, 3)),
    ]


@pytest.mark.parametrize("k1", [1, 2, 5, 21])
def test_the_grid_gives_the_k_d_trees_squared_distances_bit_for_bit(k1: int) -> None:
    for points in _clouds():
        if len(points) < k1:
            continue
        expected = KDTree(points).query(points, k=k1, sqr_dists=True)[0].reshape(len(points), k1)
        grid = NeighbourGrid(points, k1)
        found = np.concatenate(
            [grid.query(start, min(start + 333, len(points))) for start in range(0, len(points), 333)]
        )
        assert found.flags.c_contiguous
        np.testing.assert_array_equal(found, expected)


def test_a_cloud_crushed_into_one_cell_beside_a_far_point_takes_the_k_d_tree_and_keeps_its_mask() -> None:
    rng = np.random.default_rng(3)
    crushed = np.concatenate([rng.random((20_000, 3)) * 1e-3, [[1e6, 0.0, 0.0]]])  # quadratic on the grid
    assert NeighbourGrid(crushed, 21).crowded and not NeighbourGrid(_clouds()[0], 21).crowded
    distances = KDTree(crushed).query(crushed, k=21)[0][:, 1:].mean(axis=1)
    expected = distances > distances.mean() + 2.0 * distances.std(ddof=1)
    np.testing.assert_array_equal(outlier_mask(crushed, neighbours=20, std_ratio=2.0), expected)
