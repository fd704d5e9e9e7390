"""Prototype point sets g that the decoders fold into shapes, in normalised units, any size.

- ``grid``: the paper's planar grid in [-1, 1]^2 (z = 0); 100 x 100 at 10,000 points.
- ``half-cylinder``: the official code's half cylinder, angle in [0, pi] by height in [-1, 1].
- ``body``: the dataset's ``/body`` prototype (normalised with the file's normalisation): its
  rest mesh sampled by area when it has faces, else its points, resampled to the size asked.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import Body, Normalization

__all__ = ["PROTOTYPES", "PrototypeName", "make_prototype"]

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


def half_cylinder(count: int) -> Points:
    u, v = _lattice(count)
    angle = (u + 1.0) * (math.pi / 2.0)
    return _spread(np.stack([np.cos(angle), np.sin(angle), v], axis=1), count)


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
