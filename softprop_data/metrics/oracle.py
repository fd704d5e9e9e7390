"""The oracle: the noiseless truth surface sampled by area, the best a prediction can do (the floor).

``sample_surface`` draws ``count`` points uniformly by area on a triangle mesh with a seeded generator;
``frame_seed`` derives the seed from the frame uid, so a frame's oracle is the same on every run.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.errors import MetricError

__all__ = [
    "frame_seed",
    "interpolate_surface",
    "poisson_spacing",
    "sample_surface",
    "sample_surface_and_area",
    "surface_area",
    "surface_barycentrics",
]


def frame_seed(uid: str) -> int:
    """The first 8 bytes of ``sha256(uid)`` as a little-endian unsigned integer."""
    return int.from_bytes(hashlib.sha256(uid.encode("utf-8")).digest()[:8], "little")


def _triangle_areas(vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.intp]) -> npt.NDArray[np.float64]:
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return np.asarray(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1), dtype=np.float64)


def _mesh(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    points = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(faces)
    if points.ndim != 2 or points.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise MetricError(f"a mesh needs (V, 3) vertices and (T, 3) faces, got {points.shape} and {triangles.shape}")
    if len(triangles) == 0 or triangles.min() < 0 or triangles.max() >= len(points):
        raise MetricError(f"the mesh's faces must index its {len(points)} vertices")
    return points, triangles.astype(np.intp)


def surface_area(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> float:
    """The mesh's total area (mm² for mm vertices)."""
    return float(_triangle_areas(*_mesh(vertices, faces)).sum())


def sample_surface(vertices: npt.ArrayLike, faces: npt.ArrayLike, count: int, seed: int) -> npt.NDArray[np.float64]:
    """``count`` points (count, 3) uniform by area on the mesh: a triangle with probability area / total, then
    barycentric ``(1 - sqrt(r1), sqrt(r1) (1 - r2), sqrt(r1) r2)`` with r1, r2 uniform, from ``default_rng(seed)``."""
    return sample_surface_and_area(vertices, faces, count, seed)[0]


def sample_surface_and_area(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, count: int, seed: int
) -> tuple[npt.NDArray[np.float64], float]:
    """:func:`sample_surface` and :func:`surface_area` of one mesh, the triangles' areas computed once."""
    points, triangles = _mesh(vertices, faces)
    corners, weights, total = _barycentrics(points, triangles, count, seed)
    return interpolate_surface(points, corners, weights), total


def surface_barycentrics(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, count: int, seed: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """Where :func:`sample_surface` puts its points: each sample's triangle corners (count, 3) and barycentric
    weights (count, 3). ``interpolate_surface(vertices, *surface_barycentrics(...))`` is ``sample_surface``, bit
    for bit; on another mesh of the same faces (a deformed body) it gives the same places on the surface."""
    corners, weights, _ = _barycentrics(*_mesh(vertices, faces), count, seed)
    return corners, weights


def interpolate_surface(
    vertices: npt.ArrayLike, corners: npt.NDArray[np.intp], weights: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """The points ``w0 v[c0] + w1 v[c1] + w2 v[c2]`` (count, 3) of :func:`surface_barycentrics`' samples."""
    points = np.asarray(vertices, dtype=np.float64)
    a, b, c = points[corners[:, 0]], points[corners[:, 1]], points[corners[:, 2]]
    return np.asarray(weights[:, 0:1] * a + weights[:, 1:2] * b + weights[:, 2:3] * c)


def _barycentrics(
    points: npt.NDArray[np.float64], triangles: npt.NDArray[np.intp], count: int, seed: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64], float]:
    if count < 1:
        raise MetricError(f"sample at least one point, not {count}")
    areas = _triangle_areas(points, triangles)
    total = float(areas.sum())
    if not total > 0.0:
        raise MetricError("the mesh has no area to sample")
    rng = np.random.default_rng(seed)
    cumulative = np.cumsum(areas)
    chosen = np.minimum(np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right"), len(areas) - 1)
    r1, r2 = rng.random(count), rng.random(count)
    root = np.sqrt(r1)
    weights = np.stack([1.0 - root, root * (1.0 - r2), root * r2], axis=1)
    return triangles[chosen], weights, total


def poisson_spacing(area_mm2: float, count: int) -> float:
    """The 90th percentile nearest-neighbour distance of ``count`` points uniform on ``area_mm2``,
    ``sqrt(ln 10 / (pi rho))`` with rho = count / area (a planar Poisson process): what
    ``visibility.neighbour_spacing`` estimates, for the oracle without building a tree."""
    if count < 1 or not area_mm2 > 0.0:
        return 0.0
    return math.sqrt(math.log(10.0) * area_mm2 / (math.pi * count))
