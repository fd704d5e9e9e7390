"""The pixel-window search of a depth image's cloud (:func:`pixel_neighbours`, for
:func:`~softprop_data.capture.cleaning.outlier_mask`): the k nearest neighbours' squared distances of
:class:`~softprop_data.capture.knn_kernel.NeighbourGrid`, bit for bit, sooner.

Each point's candidates are the points of the pixels around its own, and its k nearest among them are kept where
they are provably the cloud's: every point lies on its pixel's ray, so a point of a pixel outside the window is at
least a computable distance away. Wider windows, then every point, for the rest. The same distances
((dx * dx + dy * dy) + dz * dz, dx = candidate - point) and the same sort (``knn_kernel.sort_into``): the same
bits. Imported on first use (numba takes a moment to import); compiled once per machine and CPU, then cached.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._numba import exact_jit
from softprop_data.capture.knn_kernel import kept_within_guess, sort_into

__all__ = ["pixel_neighbours"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_WINDOW_RADII = (3, 6, 12)  # the windows' half sides, in pixels
_WINDOW_TOLERANCE = 1e-6  # far above the rounding of a point onto its pixel's ray (1e-16)
_BRUTE_BUDGET = 20_000_000  # distances computed for the points that no window settles


@exact_jit
def _window_query(
    points: FloatArray,
    columns: IntArray,
    rows: IntArray,
    index: IntArray,
    camera: FloatArray,
    k1: int,
    radius: int,
    which: IntArray,
    out: FloatArray,
    kth: FloatArray,
) -> IntArray:
    """For each point in ``which``: the ``k1`` smallest squared distances (dx * dx + dy * dy) + dz * dz, dx =
    candidate - point, to the points whose pixels lie within ``radius`` pixels (``index``: (H, W) point index or
    -1), sorted into ``out``, where they are provably the cloud's: the k1-th below the squared distance to any
    point of a pixel outside the window (each point lies on its pixel's ray, ``camera`` fx, cx, fy, cy: outside
    the window's rays it is at least z * (radius + 1) / f / sqrt(1 + (u +- (radius + 1) / f)^2) away, from either
    side). Returns the points not settled so; ``kth`` gets each point's window k1-th (inf with fewer than k1), an
    upper bound of its true one."""
    height, width = index.shape
    fx, cx, fy, cy = camera[0], camera[1], camera[2], camera[3]
    step_x = (radius + 1) / fx
    step_y = (radius + 1) / fy
    side = 2 * radius + 1
    squared = np.empty(side * side)
    kept = np.empty(side * side)
    unsettled = np.empty(which.shape[0], np.int64)
    left = 0
    previous = np.inf
    for w in range(which.shape[0]):
        i = which[w]
        c0, r0 = columns[i], rows[i]
        qx, qy, qz = points[i, 0], points[i, 1], points[i, 2]
        m = 0
        for r in range(max(r0 - radius, 0), min(r0 + radius, height - 1) + 1):
            for c in range(max(c0 - radius, 0), min(c0 + radius, width - 1) + 1):
                j = index[r, c]
                if j >= 0:
                    dx = points[j, 0] - qx
                    dy = points[j, 1] - qy
                    dz = points[j, 2] - qz
                    squared[m] = dx * dx + dy * dy + dz * dz
                    m += 1
        if m < k1:
            kth[i] = np.inf
            unsettled[left] = i
            left += 1
            continue
        count = kept_within_guess(squared, m, kept, k1, previous)
        sort_into(kept, count, k1, out, i)
        previous = out[i, k1 - 1]
        kth[i] = previous
        u, v = (c0 - cx) / fx, (r0 - cy) / fy
        reach = min(
            step_x / math.sqrt(1.0 + (u + step_x) * (u + step_x)),
            step_x / math.sqrt(1.0 + (u - step_x) * (u - step_x)),
            step_y / math.sqrt(1.0 + (v + step_y) * (v + step_y)),
            step_y / math.sqrt(1.0 + (v - step_y) * (v - step_y)),
        )
        bound = qz * reach
        if not (qz > 0.0 and previous < bound * bound * (1.0 - _WINDOW_TOLERANCE)):
            unsettled[left] = i
            left += 1
    return unsettled[:left]


@exact_jit
def _brute_query(points: FloatArray, which: IntArray, kth: FloatArray, k1: int, out: FloatArray) -> None:
    """For each point in ``which``: the ``k1`` smallest squared distances to every point of the cloud, sorted into
    ``out``; only those within ``kth`` (an upper bound of the true k1-th) are kept for the sort."""
    n = points.shape[0]
    kept = np.empty(n)
    for w in range(which.shape[0]):
        i = which[w]
        qx, qy, qz = points[i, 0], points[i, 1], points[i, 2]
        limit = kth[i]
        count = 0
        for j in range(n):
            dx = points[j, 0] - qx
            dy = points[j, 1] - qy
            dz = points[j, 2] - qz
            value = dx * dx + dy * dy + dz * dz
            kept[count] = value
            count += value <= limit
        sort_into(kept, count, k1, out, i)


def pixel_neighbours(
    points: FloatArray,
    columns: npt.NDArray[np.integer[Any]],
    rows: npt.NDArray[np.integer[Any]],
    shape: tuple[int, int],
    camera: tuple[float, float, float, float],
    k1: int,
) -> FloatArray | None:
    """(N, k1) C-contiguous float64: each point's sorted squared distances to its ``k1`` nearest points of the
    cloud (itself included), bit for bit :class:`NeighbourGrid`'s, for a cloud of depth-image pixels:
    ``points`` (N, 3) float64 the back-projections z * ((column - cx) / fx, (row - cy) / fy, 1), z > 0, of
    distinct pixels (``columns``, ``rows`` in an image of ``shape`` (H, W); ``camera`` fx, cx, fy, cy).

    The candidates are the points of the pixels around each one (a window of 7 x 7, then 13 x 13 and 25 x 25
    for the points it does not settle, then every point for the few left), kept only where nothing outside the
    window can be nearer (:func:`_window_query`). None where too many points are left for the last step (a sparse
    or crushed cloud), or for intrinsics without positive focal lengths: the caller takes the grid instead."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    height, width = shape
    if not (camera[0] > 0.0 and camera[2] > 0.0 and len(points) >= k1 >= 1):
        return None
    index = np.full((height, width), -1, dtype=np.int64)
    columns = np.ascontiguousarray(columns, dtype=np.int64)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    index[rows, columns] = np.arange(len(points))
    out = np.empty((len(points), k1), dtype=np.float64)
    kth = np.full(len(points), np.inf)
    which = np.arange(len(points), dtype=np.int64)
    camera_array = np.array(camera, dtype=np.float64)
    for radius in _WINDOW_RADII:
        which = _window_query(points, columns, rows, index, camera_array, k1, radius, which, out, kth)
        if len(which) == 0:
            return out
    if len(which) * len(points) > _BRUTE_BUDGET:
        return None
    _brute_query(points, which, kth, k1, out)
    return out
