"""Exact nearest-neighbour distances between point clouds, the one primitive every metric uses."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.errors import MetricError

__all__ = ["KDTree", "as_cloud", "kd_tree", "limit_openmp_this_thread", "nearest_distances", "tree_distances"]

try:
    import pykdtree.kdtree as _pykdtree
except ImportError:  # pragma: no cover - pykdtree is a dependency; scipy is the safety net
    _pykdtree = None  # type: ignore[assignment]


def as_cloud(points: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    """``points`` as a C-contiguous (N, 3) float64 array of finite values with N >= 1, in mm."""
    cloud = np.ascontiguousarray(points, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise MetricError(f"{name} cloud must have shape (N, 3), got {cloud.shape}")
    if cloud.shape[0] == 0:
        raise MetricError(f"{name} cloud is empty: there is nothing to score")
    if not np.isfinite(cloud).all():
        raise MetricError(f"{name} cloud has non-finite coordinates")
    return cloud


def nearest_distances(queries: npt.ArrayLike, references: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Exact Euclidean distance from each query point to its nearest reference point.

    ``d_i = min_j ||q_i - r_j||_2`` for queries (N, 3) and references (M, 3), returned as
    (N,) float64 in the inputs' unit (mm). Computed in float64 with a k-d tree and no
    approximation (eps = 0): pykdtree, or scipy's cKDTree where pykdtree is missing.
    """
    query = as_cloud(queries, "query")
    reference = as_cloud(references, "reference")
    if _pykdtree is None:  # pragma: no cover
        from scipy.spatial import cKDTree

        distances, _ = cKDTree(reference).query(query, k=1, eps=0)
        return np.asarray(distances, dtype=np.float64)
    squared, _ = _pykdtree.KDTree(reference).query(query, k=1, eps=0, sqr_dists=True)
    # sqrt of the exact float64 square matches what scipy returns, bit for bit
    return np.sqrt(np.asarray(squared, dtype=np.float64))


class KDTree:
    """An exact k-d tree over one cloud (pykdtree, or scipy's cKDTree where pykdtree is missing), built once
    and queried for every use: the other cloud's nearest distances and the cloud's own neighbour spacing."""

    def __init__(self, cloud: npt.NDArray[np.float64]) -> None:
        self.cloud = cloud
        if _pykdtree is None:  # pragma: no cover
            from scipy.spatial import cKDTree

            self._scipy: Any = cKDTree(cloud)
        else:
            self._tree = _pykdtree.KDTree(cloud)

    def distances(self, queries: npt.NDArray[np.float64], k: int = 1) -> npt.NDArray[np.float64]:
        """Exact distances (N,) (k = 1) or (N, k) from each query to its k nearest points of the cloud."""
        if _pykdtree is None:  # pragma: no cover
            found, _ = self._scipy.query(queries, k=k, eps=0)
            return np.asarray(found, dtype=np.float64)
        squared, _ = self._tree.query(queries, k=k, eps=0, sqr_dists=True)
        # sqrt of the exact float64 square matches what scipy returns, bit for bit
        return np.sqrt(np.asarray(squared, dtype=np.float64))


def kd_tree(points: npt.ArrayLike, name: str) -> KDTree:
    """The tree of ``points`` (checked by :func:`as_cloud`)."""
    return KDTree(as_cloud(points, name))


def tree_distances(tree: KDTree, queries: npt.ArrayLike, name: str = "query") -> npt.NDArray[np.float64]:
    """``d(q, cloud)`` for every query point: the tree's exact nearest distances."""
    return tree.distances(as_cloud(queries, name))


@functools.cache
def _omp_set_num_threads() -> Callable[[ctypes.c_int], Any] | None:
    candidates: list[str] = []
    if _pykdtree is not None:
        # a wheel bundles its own libgomp; the system one would not reach pykdtree's threads
        libs = Path(_pykdtree.__file__).resolve().parent.parent / "pykdtree.libs"
        candidates += [str(path) for path in sorted(libs.glob("libgomp*"))]
    found = ctypes.util.find_library("gomp")
    candidates += [found] if found and not candidates else []
    for candidate in candidates:
        try:
            return ctypes.CDLL(candidate).omp_set_num_threads
        except (OSError, AttributeError):
            continue
    return None


def limit_openmp_this_thread(threads: int = 1) -> bool:
    """Cap pykdtree's OpenMP team for queries made from the calling thread; False if impossible.

    OpenMP keeps the thread count per calling thread, so worker threads that each score
    whole frames can run one OpenMP thread apiece instead of oversubscribing the cores.
    """
    setter = _omp_set_num_threads()
    if setter is None:
        return False
    setter(ctypes.c_int(threads))
    return True
