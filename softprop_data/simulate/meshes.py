"""Closed triangle meshes built as surfaces of revolution, and seeded colour-patch painting.

All lengths are millimetres. Meshes are outward-oriented (counter-clockwise seen from outside).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "TriangleMesh",
    "capsule",
    "ellipsoid",
    "paint_patches",
    "revolve",
    "rounded_box_tube",
    "sphere",
    "surface_samples",
]

FloatArray = npt.NDArray[np.floating[Any]]


@dataclass(frozen=True)
class TriangleMesh:
    vertices: FloatArray  # (V, 3) mm
    faces: npt.NDArray[np.int32]  # (T, 3)

    def signed_volume(self) -> float:
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    def vertex_normals(self, vertices: FloatArray | None = None) -> FloatArray:
        points = self.vertices if vertices is None else vertices
        a, b, c = (points[self.faces[:, k]] for k in range(3))
        face_normals = np.cross(b - a, c - a)
        normals = np.zeros_like(points)
        for k in range(3):
            np.add.at(normals, self.faces[:, k], face_normals)
        return np.asarray(normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12))


def revolve(axial: FloatArray, scale: FloatArray, section: FloatArray) -> TriangleMesh:
    """Sweep a closed cross-section along z.

    ``axial`` (K,) are z positions, ``scale`` (K,) the section's scale at each (0 at the two poles),
    ``section`` (S, 2) the unit cross-section, counter-clockwise. The first and last rings are
    the poles: one vertex each, whatever their scale.
    """
    rings = len(axial)
    segments = len(section)
    vertices = [np.array([[0.0, 0.0, axial[0]]])]
    for k in range(1, rings - 1):
        ring = np.column_stack([section * scale[k], np.full(segments, axial[k])])
        vertices.append(ring)
    vertices.append(np.array([[0.0, 0.0, axial[-1]]]))
    points = np.concatenate(vertices)
    bottom, top = 0, len(points) - 1

    def ring_index(k: int, j: int | npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        return np.asarray(1 + (k - 1) * segments + (np.asarray(j) % segments))

    j = np.arange(segments)
    faces = [np.column_stack([np.full(segments, bottom), ring_index(1, j + 1), ring_index(1, j)])]
    for k in range(1, rings - 2):
        a, b = ring_index(k, j), ring_index(k, j + 1)
        c, d = ring_index(k + 1, j), ring_index(k + 1, j + 1)
        faces += [np.column_stack([a, b, d]), np.column_stack([a, d, c])]
    faces.append(np.column_stack([ring_index(rings - 2, j), ring_index(rings - 2, j + 1), np.full(segments, top)]))
    return TriangleMesh(points, np.concatenate(faces).astype(np.int32))


def _circle(segments: int) -> FloatArray:
    angle = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    return np.column_stack([np.cos(angle), np.sin(angle)])


def sphere(radius: float, rings: int = 32, segments: int = 48) -> TriangleMesh:
    polar = np.linspace(np.pi, 0.0, rings)
    return revolve(radius * np.cos(polar), radius * np.sin(polar), _circle(segments))


def ellipsoid(semi_axes: tuple[float, float, float], rings: int = 32, segments: int = 48) -> TriangleMesh:
    unit = sphere(1.0, rings, segments)
    return TriangleMesh(unit.vertices * np.asarray(semi_axes), unit.faces)


def capsule(length: float, radius: float, rings: int = 40, segments: int = 32) -> TriangleMesh:
    """A cylinder of ``length`` between its cap centres, from z=0 to z=length, with hemispherical caps."""
    cap = max(4, rings // 5)
    polar_bottom = np.linspace(np.pi, np.pi / 2, cap, endpoint=False)
    polar_top = np.linspace(np.pi / 2, 0.0, cap)
    body = np.linspace(0.0, length, rings - 2 * cap + 2)[1:-1]
    axial = np.concatenate([radius * np.cos(polar_bottom), body, length + radius * np.cos(polar_top)])
    scale = np.concatenate([radius * np.sin(polar_bottom), np.full(len(body), radius), radius * np.sin(polar_top)])
    return revolve(axial, scale, _circle(segments))


def rounded_box_tube(length: float, width: float, height: float, rings: int = 60, segments: int = 40) -> TriangleMesh:
    """A closed tube of rounded-rectangle section (superellipse, exponent 4) along z from 0 to length."""
    angle = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    cosine, sine = np.cos(angle), np.sin(angle)
    section = np.column_stack(
        [width / 2 * np.sign(cosine) * np.abs(cosine) ** 0.5, height / 2 * np.sign(sine) * np.abs(sine) ** 0.5]
    )
    cap = 4
    end = min(width, height) / 2
    polar_bottom = np.linspace(np.pi, np.pi / 2, cap, endpoint=False)
    polar_top = np.linspace(np.pi / 2, 0.0, cap)
    body = np.linspace(0.0, length, rings - 2 * cap + 2)[1:-1]
    axial = np.concatenate([end * 0.3 * np.cos(polar_bottom), body, length + end * 0.3 * np.cos(polar_top)])
    scale = np.concatenate([np.sin(polar_bottom), np.ones(len(body)), np.sin(polar_top)])
    return revolve(axial, scale, section)


def paint_patches(
    vertices: FloatArray,
    rng: np.random.Generator,
    patches: int = 60,
    saturation: float = 0.8,
    tie_robust: bool = False,
) -> npt.NDArray[np.uint8]:
    """Random colour patches: each vertex takes the colour of its nearest random patch centre.

    ``tie_robust`` (generation 2) rounds the squared distances to 1e-6 mm² first, so that a vertex equidistant
    from two centres takes the first on every CPU: mesh vertices come from numpy's sin and cos, whose SIMD code
    differs by CPU in the last bits.
    """
    centres = vertices[rng.choice(len(vertices), size=min(patches, len(vertices)), replace=False)]
    palette = rng.uniform(0.0, 1.0, size=(len(centres), 3))
    grey = palette.mean(axis=1, keepdims=True)
    palette = (
        grey + saturation * (palette - grey) / np.maximum(np.abs(palette - grey).max(axis=1, keepdims=True), 1e-6) * 0.5
    )
    squared = ((vertices[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    nearest = np.argmin(np.round(squared, 6) if tie_robust else squared, axis=1)
    return np.asarray(np.clip(palette[nearest] * 255.0, 0, 255), dtype=np.uint8)


def surface_samples(mesh: TriangleMesh, count: int, rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """Area-weighted random points on a mesh: the decoders' prototype."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    areas = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    points = a[faces] + (b[faces] - a[faces]) * u[:, None] + (c[faces] - a[faces]) * v[:, None]
    return np.asarray(points, dtype=np.float32)
