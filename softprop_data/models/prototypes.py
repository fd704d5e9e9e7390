"""Prototype point sets g that the decoders fold into shapes, in normalised units, any size.

- ``grid``: the paper's planar grid in [-1, 1]^2 (z = 0); 100 x 100 at 10,000 points.
- ``half-cylinder``: the official DeepSoRo code's half cylinder (``prototype_half_cylinder`` in
  its ``model.py``): radius 0.25 about the y axis, height y in [-0.5, 0.5], the half on the -z side
  (x = 0.25 cos t, z = 0.25 sin t, t in [-pi, 0]); 100 heights by 100 angles at 10,000 points.
  The official code spaces both by 1/100 from one end and stops one step short of the other
  (t to -0.99 pi, y to 0.49); here both ends are included, as in ``grid``.
- ``body``: the dataset's ``/body`` prototype (normalised with the file's normalisation): its
  rest mesh sampled by area when it has faces, else its points, resampled to the size asked.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import Body, Normalization

__all__ = ["HALF_CYLINDER_HEIGHT", "HALF_CYLINDER_RADIUS", "PROTOTYPES", "PrototypeName", "make_prototype"]

PrototypeName = Literal["grid", "half-cylinder", "body"]
PROTOTYPES: tuple[PrototypeName, ...] = ("grid", "half-cylinder", "body")
Points = npt.NDArray[np.float32]


def _spread(points: npt.NDArray[np.floating[Any]], count: int) -> Points:
    """``count`` of ``points``, evenly spaced through their order (all of them when sizes match)."""
    chosen = np.linspace(0, len(points) - 1, count).round().astype(np.int64)
    return np.ascontiguousarray(points[chosen], dtype=np.float32)


def _lattice(count: int) -> tuple[npt.NDArray[np.floating[Any]], npt.NDArray[np.floating[Any]]]:
    side = math.ceil(math.sqrt(count))
    u, v = np.meshgrid(np.linspace(-1.0, 1.0, side), np.linspace(-1.0, 1.0, side), indexing="ij")
    return u.ravel(), v.ravel()


def grid(count: int) -> Points:
    u, v = _lattice(count)
    return _spread(np.stack([u, v, np.zeros_like(u)], axis=1), count)


HALF_CYLINDER_RADIUS = 0.25
HALF_CYLINDER_HEIGHT = (-0.5, 0.5)


def half_cylinder(count: int) -> Points:
    height, around = _lattice(count)  # the angle varies fastest, as in the official code
    angle = -(around + 1.0) * (math.pi / 2.0)  # [-pi, 0]
    low, high = HALF_CYLINDER_HEIGHT
    y = low + (height + 1.0) * ((high - low) / 2.0)
    x, z = HALF_CYLINDER_RADIUS * np.cos(angle), HALF_CYLINDER_RADIUS * np.sin(angle)
    return _spread(np.stack([x, y, z], axis=1), count)


def _mesh_samples(vertices: npt.NDArray[np.floating[Any]], faces: npt.NDArray[np.int64], count: int) -> Points:
    corners = vertices[faces]
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    rng = np.random.default_rng(0)  # fixed: the prototype is part of the model, not of the data
    chosen = rng.choice(len(faces), size=count, p=areas / areas.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    weights = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    return np.asarray(np.einsum("nk,nkd->nd", weights, corners[chosen]), dtype=np.float32)


def body_prototype(body: Body, normalization: Normalization, count: int) -> Points:
    if body.rest_shape is not None and body.rest_faces is not None and len(body.rest_faces) > 0:
        vertices = normalization.to_normalized(np.asarray(body.rest_shape, dtype=np.float64))
        return _mesh_samples(vertices, np.asarray(body.rest_faces, dtype=np.int64), count)
    points = normalization.to_normalized(np.asarray(body.prototype, dtype=np.float64))
    return _spread(points, count)


def make_prototype(
    name: str, count: int, body: Body | None = None, normalization: Normalization | None = None
) -> Points:
    """(count, 3) float32 prototype points; ``body`` needs the dataset's body and normalisation."""
    if count < 1:
        raise ValueError(f"a prototype needs at least one point, not {count}")
    if name == "grid":
        return grid(count)
    if name == "half-cylinder":
        return half_cylinder(count)
    if name == "body":
        if body is None or normalization is None:
            raise ValueError("the body prototype needs the dataset's body and normalisation")
        return body_prototype(body, normalization, count)
    raise ValueError(f"unknown prototype {name!r}; use one of {', '.join(PROTOTYPES)}")
