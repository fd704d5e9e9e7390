"""The compiled grid search, and the pixel-window search of a depth image's cloud, give pykdtree's squared neighbour
distances bit for bit (outlier_mask relies on it)."""

from __future__ import annotations

import numpy as np
import pytest
from pykdtree.kdtree import KDTree

from softprop_data.capture import pixel_knn_kernel
from softprop_data.capture.cleaning import ImagePixels, outlier_mask
from softprop_data.capture.knn_kernel import NeighbourGrid
from softprop_data.capture.pixel_knn_kernel import pixel_neighbours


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


def _depth_cloud(seed: int, holes: float) -> tuple[np.ndarray, ImagePixels]:
    """A depth image's back-projection with depth edges, a slanted plane, noise and holes (a sparse part)."""
    rng = np.random.default_rng(seed)
    height, width = 90, 120
    fx, cx, fy, cy = 285.0, 59.5, 290.0, 44.5
    columns, rows = np.meshgrid(np.arange(width), np.arange(height))
    z = np.round(900.0 + 2.5 * columns + 4.0 * rng.standard_normal(columns.shape))
    z[20:50, 30:70] = np.round(600.0 + 3.0 * rng.standard_normal((30, 40)))  # a near box: depth edges
    keep = rng.random(z.shape) > holes
    keep[60:, :40] &= rng.random((30, 40)) > 0.9  # a sparse corner: the wider windows and the last step
    column, row, depth = columns[keep], rows[keep], z[keep].astype(np.float64)
    points = np.column_stack([(column - cx) / fx * depth, (row - cy) / fy * depth, depth])
    return points, ImagePixels(column, row, (height, width), (fx, cx, fy, cy))


@pytest.mark.parametrize("seed", range(3))
def test_the_pixel_window_search_gives_the_grids_squared_distances_bit_for_bit(seed: int) -> None:
    points, pixels = _depth_cloud(seed, holes=0.2)
    for k1 in (1, 5, 21):
        found = pixel_neighbours(points, pixels.columns, pixels.rows, pixels.shape, pixels.camera, k1)
        assert found is not None and found.flags.c_contiguous
        np.testing.assert_array_equal(found, NeighbourGrid(points, k1).query(0, len(points)))
    np.testing.assert_array_equal(outlier_mask(points, pixels=pixels), outlier_mask(points))
    np.testing.assert_array_equal(outlier_mask(points, 7, 1.5, pixels=pixels), outlier_mask(points, 7, 1.5))


def test_the_pixel_window_search_hands_a_sparse_cloud_or_odd_intrinsics_back_to_the_grid(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    points, pixels = _depth_cloud(5, holes=0.97)  # few points per window: most need the last step
    assert pixel_neighbours(points, pixels.columns, pixels.rows, pixels.shape, (-1.0, 0.0, 1.0, 0.0), 21) is None
    monkeypatch.setattr(pixel_knn_kernel, "_BRUTE_BUDGET", 0)
    assert pixel_neighbours(points, pixels.columns, pixels.rows, pixels.shape, pixels.camera, 21) is None
    np.testing.assert_array_equal(outlier_mask(points, pixels=pixels), outlier_mask(points))
