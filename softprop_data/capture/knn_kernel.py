"""Compiled k-nearest-neighbour distances of a cloud to itself (:func:`~softprop_data.capture.cleaning.outlier_mask`).

An exact search on a uniform grid: the points sorted by cell, each cell's neighbourhood (its 3 x 3 x 3 cells)
gathered once for all the points in it, and every point's squared distances to those candidates computed as
(dx * dx + dy * dy) + dz * dz in float64, dx = candidate - point: the arithmetic of pykdtree (the k-d tree it
replaces), so each distance has the same bits. A point keeps the k smallest (a multiset: ties do not matter),
sorted ascending, as pykdtree returns them; where a point's k-th distance reaches beyond the gathered cells
(or a cell has too few candidates), a search in growing shells of cells finds them, pruning cells farther than
the current k-th. Cell bounds are widened by a tolerance far above rounding, so no nearer point is missed.
Only plain IEEE operations (no ``fastmath``): the same bits on every CPU.

The cell size (1.6 times the median k-th neighbour distance of a few sampled points) only sets the speed.

A query's few dozen values are sorted by a network of minima and maxima (no branch for random distances to
mispredict), which gives the same sorted values as any sort (:func:`sort_into`; also the pixel-window search of
a depth image's cloud, :mod:`softprop_data.capture.pixel_knn_kernel`).
Imported on first use (numba takes a moment to import); compiled once per machine and CPU, then cached.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import literal_unroll

from softprop_data._numba import exact_jit

__all__ = ["NeighbourGrid", "kept_within_guess", "sort_into"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_CELL_FACTOR = 1.6  # cell size / sampled median k-th neighbour distance
_SAMPLES = 16
_RELATIVE_TOLERANCE = 1e-9
CROWDED_CELL = 4096
"""A cell holding more points than this (or 64 k) makes the grid quadratic in them (a cloud crushed into a few
millimetres beside a far point): ``NeighbourGrid.crowded``, and the caller takes the k-d tree instead."""


@exact_jit
def _select(values: FloatArray, count: int, k: int) -> None:
    """Reorder ``values[:count]`` so that ``values[:k]`` hold its k smallest (in any order): Hoare's quickselect."""
    left = 0
    right = count - 1
    target = k - 1
    while right > left:
        a = values[left]
        b = values[(left + right) >> 1]
        c = values[right]
        pivot = max(min(a, b), min(max(a, b), c))  # the median of three
        i = left
        j = right
        while i <= j:
            while values[i] < pivot:
                i += 1
            while values[j] > pivot:
                j -= 1
            if i <= j:
                values[i], values[j] = values[j], values[i]
                i += 1
                j -= 1
        if target <= j:
            right = j
        elif target >= i:
            left = i
        else:
            break


@exact_jit
def _sample_radius(points: FloatArray, k1: int, samples: int) -> float:
    """The median, over ``samples`` evenly spaced points, of the distance to their ``k1``-th nearest (self included)."""
    n = points.shape[0]
    step = max(1, n // samples)
    squared = np.empty(n)
    radii = np.empty((n + step - 1) // step)
    for index in range(radii.shape[0]):
        s = index * step
        for j in range(n):
            dx = points[j, 0] - points[s, 0]
            dy = points[j, 1] - points[s, 1]
            dz = points[j, 2] - points[s, 2]
            squared[j] = dx * dx + dy * dy + dz * dz
        _select(squared, n, k1)
        kth = squared[0]
        for j in range(1, k1):
            kth = max(kth, squared[j])
        radii[index] = math.sqrt(kth)
    radii.sort()
    return float(radii[radii.shape[0] // 2])


@exact_jit
def _build(
    points: FloatArray, h: float, lo: FloatArray, dims: IntArray
) -> tuple[IntArray, IntArray, FloatArray, IntArray]:
    """Each point's cell, each cell's first index in the sorted order (ncells + 1), the points sorted by cell
    (stable) and the original index of each sorted point."""
    n = points.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    cell = np.empty(n, np.int64)
    for i in range(n):
        cx = min(int((points[i, 0] - lo[0]) / h), nx - 1)
        cy = min(int((points[i, 1] - lo[1]) / h), ny - 1)
        cz = min(int((points[i, 2] - lo[2]) / h), nz - 1)
        cell[i] = (cx * ny + cy) * nz + cz
    cells = nx * ny * nz
    start = np.zeros(cells + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    ordered = np.empty((n, 3))
    order = np.empty(n, np.int64)
    for i in range(n):
        j = fill[cell[i]]
        fill[cell[i]] += 1
        ordered[j, 0] = points[i, 0]
        ordered[j, 1] = points[i, 1]
        ordered[j, 2] = points[i, 2]
        order[j] = i
    return cell, start, ordered, order


@exact_jit
def _insert(best: FloatArray, k1: int, value: float) -> None:
    t = k1 - 1
    while t > 0 and best[t - 1] > value:
        best[t] = best[t - 1]
        t -= 1
    best[t] = value


@exact_jit
def _search(
    qx: float,
    qy: float,
    qz: float,
    c: int,
    k1: int,
    h: float,
    lo: FloatArray,
    dims: IntArray,
    start: IntArray,
    ordered: FloatArray,
    tol: float,
    best: FloatArray,
) -> None:
    """The ``k1`` smallest squared distances from (qx, qy, qz) in cell ``c``, into ``best`` (sorted): shells of
    cells around ``c`` until the k-th distance lies inside the cells searched, pruning cells beyond it."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    cz = c % nz
    cy = (c // nz) % ny
    cx = c // (ny * nz)
    for j in range(k1):
        best[j] = np.inf
    r = 0
    while True:
        x0, x1 = max(cx - r, 0), min(cx + r, nx - 1)
        y0, y1 = max(cy - r, 0), min(cy + r, ny - 1)
        z0, z1 = max(cz - r, 0), min(cz + r, nz - 1)
        for ix in range(x0, x1 + 1):
            gx = max(lo[0] + ix * h - tol - qx, qx - (lo[0] + (ix + 1) * h + tol), 0.0)
            if gx * gx > best[k1 - 1]:
                continue
            edge_x = ix == cx - r or ix == cx + r
            for iy in range(y0, y1 + 1):
                gy = max(lo[1] + iy * h - tol - qy, qy - (lo[1] + (iy + 1) * h + tol), 0.0)
                gxy = gx * gx + gy * gy
                if gxy > best[k1 - 1]:
                    continue
                edge_y = edge_x or iy == cy - r or iy == cy + r
                base = (ix * ny + iy) * nz
                for iz in range(z0, z1 + 1):
                    if not (edge_y or iz == cz - r or iz == cz + r):
                        continue  # searched in an earlier shell
                    gz = max(lo[2] + iz * h - tol - qz, qz - (lo[2] + (iz + 1) * h + tol), 0.0)
                    if gxy + gz * gz > best[k1 - 1]:
                        continue
                    for j in range(start[base + iz], start[base + iz + 1]):
                        dx = ordered[j, 0] - qx
                        dy = ordered[j, 1] - qy
                        dz = ordered[j, 2] - qz
                        value = dx * dx + dy * dy + dz * dz
                        if value < best[k1 - 1]:
                            _insert(best, k1, value)
        if x0 == 0 and x1 == nx - 1 and y0 == 0 and y1 == ny - 1 and z0 == 0 and z1 == nz - 1:
            return
        margin = np.inf
        if cx - r > 0:
            margin = min(margin, qx - (lo[0] + (cx - r) * h))
        if cx + r < nx - 1:
            margin = min(margin, lo[0] + (cx + r + 1) * h - qx)
        if cy - r > 0:
            margin = min(margin, qy - (lo[1] + (cy - r) * h))
        if cy + r < ny - 1:
            margin = min(margin, lo[1] + (cy + r + 1) * h - qy)
        if cz - r > 0:
            margin = min(margin, qz - (lo[2] + (cz - r) * h))
        if cz + r < nz - 1:
            margin = min(margin, lo[2] + (cz + r + 1) * h - qz)
        margin -= tol
        if margin > 0.0 and best[k1 - 1] <= margin * margin * (1.0 - _RELATIVE_TOLERANCE):
            return
        r += 1


@exact_jit
def _query(
    first: int,
    last: int,
    k1: int,
    h: float,
    lo: FloatArray,
    dims: IntArray,
    start: IntArray,
    ordered: FloatArray,
    order: IntArray,
    tol: float,
    out: FloatArray,
) -> None:
    """Rows ``first`` to ``last`` (original indices) of the sorted ``k1`` smallest squared distances, into ``out``."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    capacity = 256
    bx = np.empty(capacity)
    by = np.empty(capacity)
    bz = np.empty(capacity)
    squared = np.empty(capacity)
    kept = np.empty(capacity)
    best = np.empty(k1)
    previous = np.inf
    for c in range(nx * ny * nz):
        s0, s1 = start[c], start[c + 1]
        wanted = False
        for i in range(s0, s1):
            if first <= order[i] < last:
                wanted = True
                break
        if not wanted:
            continue
        cz = c % nz
        cy = (c // nz) % ny
        cx = c // (ny * nz)
        x0, x1 = max(cx - 1, 0), min(cx + 1, nx - 1)
        y0, y1 = max(cy - 1, 0), min(cy + 1, ny - 1)
        z0, z1 = max(cz - 1, 0), min(cz + 1, nz - 1)
        m = 0
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                base = (ix * ny + iy) * nz
                a, b = start[base + z0], start[base + z1 + 1]
                if m + (b - a) > capacity:
                    capacity = 2 * (m + (b - a))
                    grown_x = np.empty(capacity)
                    grown_y = np.empty(capacity)
                    grown_z = np.empty(capacity)
                    grown_x[:m] = bx[:m]
                    grown_y[:m] = by[:m]
                    grown_z[:m] = bz[:m]
                    bx, by, bz = grown_x, grown_y, grown_z
                    squared = np.empty(capacity)
                    kept = np.empty(capacity)
                for j in range(a, b):
                    bx[m], by[m], bz[m] = ordered[j, 0], ordered[j, 1], ordered[j, 2]
                    m += 1
        low_x = -np.inf if x0 == 0 else lo[0] + x0 * h
        high_x = np.inf if x1 == nx - 1 else lo[0] + (x1 + 1) * h
        low_y = -np.inf if y0 == 0 else lo[1] + y0 * h
        high_y = np.inf if y1 == ny - 1 else lo[1] + (y1 + 1) * h
        low_z = -np.inf if z0 == 0 else lo[2] + z0 * h
        high_z = np.inf if z1 == nz - 1 else lo[2] + (z1 + 1) * h
        for i in range(s0, s1):
            row = order[i]
            if not first <= row < last:
                continue
            qx, qy, qz = ordered[i, 0], ordered[i, 1], ordered[i, 2]
            margin = min(qx - low_x, high_x - qx, qy - low_y, high_y - qy, qz - low_z, high_z - qz) - tol
            done = False
            if m >= k1 and margin > 0.0:
                for j in range(m):
                    dx = bx[j] - qx
                    dy = by[j] - qy
                    dz = bz[j] - qz
                    squared[j] = dx * dx + dy * dy + dz * dz
                count = kept_within_guess(squared, m, kept, k1, previous)
                sort_into(kept, count, k1, out, row - first)
                previous = out[row - first, k1 - 1]
                done = previous <= margin * margin * (1.0 - _RELATIVE_TOLERANCE)
            if not done:
                _search(qx, qy, qz, c, k1, h, lo, dims, start, ordered, tol, best)
                for j in range(k1):
                    out[row - first, j] = best[j]


class NeighbourGrid:
    """Sorted squared distances from each point of a cloud to its ``k1`` nearest points of the same cloud
    (itself included, at 0), bit for bit those of ``pykdtree.kdtree.KDTree(points).query(points, k1,
    sqr_dists=True)``. ``points`` (N, 3) float64, finite, N >= ``k1`` >= 1."""

    def __init__(self, points: FloatArray, k1: int) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.k1 = int(k1)
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        extent = float(np.max(hi - lo))
        h = _CELL_FACTOR * float(_sample_radius(self.points, self.k1, _SAMPLES))
        if not (math.isfinite(h) and h > 0.0):
            h = extent / max(1.0, len(self.points) ** (1.0 / 3.0)) if extent > 0.0 else 1.0
        limit = 4 * len(self.points) + 64  # cells: bounded memory whatever the cloud's shape
        while True:
            dims = np.floor((hi - lo) / h).astype(np.int64) + 1
            if int(np.prod(dims.astype(np.float64))) <= limit:
                break
            h *= 1.25
        self.h, self.lo, self.dims = h, lo, dims
        self.tol = _RELATIVE_TOLERANCE * (float(np.max(np.abs(self.points))) + h)
        _, self.start, self.ordered, self.order = _build(self.points, h, lo, dims)
        self.crowded = int(np.diff(self.start).max()) > max(CROWDED_CELL, 64 * self.k1)

    def query(self, first: int, last: int) -> FloatArray:
        """(last - first, k1) C-contiguous float64: rows ``first`` to ``last`` of the cloud's sorted squared
        distances."""
        out = np.empty((last - first, self.k1), dtype=np.float64)
        _query(first, last, self.k1, self.h, self.lo, self.dims, self.start, self.ordered, self.order, self.tol, out)
        return out


def _merge_network(size: int) -> tuple[tuple[int, int], ...]:
    """Batcher's odd-even merge sort for ``size`` (a power of two) values: its compare-exchange pairs, in order."""
    pairs: list[tuple[int, int]] = []

    def merge(low: int, high: int, step: int) -> None:
        double = 2 * step
        if double < high - low:
            merge(low, high, double)
            merge(low + step, high, double)
            pairs.extend((i, i + step) for i in range(low + step, high - step, double))
        else:
            pairs.append((low, low + step))

    def sort(low: int, high: int) -> None:
        if high > low:
            middle = low + (high - low) // 2
            sort(low, middle)
            sort(middle + 1, high)
            merge(low, high, 1)

    sort(0, size - 1)
    return tuple(pairs)


_NETWORK = _merge_network(32)  # 191 compare-exchanges: the few dozen values of a query, without branches


@exact_jit
def kept_within_guess(squared: FloatArray, m: int, kept: FloatArray, k1: int, previous: float) -> int:
    """Copy into ``kept`` the first ``m`` of ``squared`` that lie within a guess (the previous point's k-th squared
    distance, widened by 1.25, doubled until at least ``k1`` do); their count. The k1 smallest are among them."""
    guess = previous * 1.25
    while True:
        count = 0
        for j in range(m):
            value = squared[j]
            kept[count] = value
            count += value <= guess
        if count >= k1:
            return count
        guess = guess * 2.0 if guess > 0.0 else np.inf


@exact_jit
def sort_into(kept: FloatArray, count: int, k1: int, out: FloatArray, row: int) -> None:
    """The ``k1`` smallest of ``kept[:count]`` (count >= k1), ascending, into ``out[row]``: up to 32 values through
    a sorting network of minima and maxima (padded with infinities; no branch for random distances to
    mispredict), more by quickselect and an insertion sort. The same sorted values either way."""
    if count <= 32 and kept.shape[0] >= 32:
        for j in range(count, 32):
            kept[j] = np.inf
        for pair in literal_unroll(_NETWORK):
            a = kept[pair[0]]
            b = kept[pair[1]]
            kept[pair[0]] = min(a, b)
            kept[pair[1]] = max(a, b)
        for j in range(k1):
            out[row, j] = kept[j]
        return
    if count > 4 * k1:
        _select(kept, count, k1)
        count = k1
    for j in range(1, count):  # insertion sort
        value = kept[j]
        t = j
        while t > 0 and kept[t - 1] > value:
            kept[t] = kept[t - 1]
            t -= 1
        kept[t] = value
    for j in range(k1):
        out[row, j] = kept[j]
