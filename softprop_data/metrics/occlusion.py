"""Occlusion-aware scoring: keep only predicted points the ground-truth view could have seen."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.distances import as_cloud
from softprop_data.metrics.errors import MetricError

__all__ = ["occluded_filter"]


def occluded_filter(
    points_body: npt.ArrayLike,
    T_view_body: npt.ArrayLike,
    intrinsics: npt.ArrayLike,
    visibility: npt.ArrayLike,
) -> npt.NDArray[np.bool_]:
    """Mask (N,) of the predicted points that fall where the ground-truth view could see the body.

    A point ``x`` (mm, body frame) is kept when, with ``[X, Y, Z] = T_view_body @ [x, 1]``
    (view frame, mm), ``Z > 0`` (in front of the camera) and its pinhole projection
    ``[u, v, 1] ~ K @ [X, Y, Z]`` (pixel centres at integer coordinates, rounded to the nearest
    pixel, halves up) lies inside the image on a pixel with ``visibility[v, u]`` True.
    Scoring only those points stops occluded parts the view never saw counting as errors.
    """
    points = as_cloud(points_body, "predicted")
    pose, camera = np.asarray(T_view_body, np.float64), np.asarray(intrinsics, np.float64)
    mask = np.asarray(visibility, dtype=bool)
    if pose.shape != (4, 4) or camera.shape != (3, 3) or mask.ndim != 2:
        shapes = f"{pose.shape}, {camera.shape}, {mask.shape}"
        raise MetricError(f"need a 4x4 pose, 3x3 intrinsics and an (H, W) mask; got {shapes}")
    view = points @ pose[:3, :3].T + pose[:3, 3]
    keep = view[:, 2] > 0.0
    pixels = view[keep] @ camera.T
    u = np.floor(pixels[:, 0] / pixels[:, 2] + 0.5)
    v = np.floor(pixels[:, 1] / pixels[:, 2] + 0.5)
    height, width = mask.shape
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    seen = np.zeros(u.shape, dtype=bool)
    seen[inside] = mask[v[inside].astype(np.intp), u[inside].astype(np.intp)]
    keep[keep] = seen
    return np.asarray(keep, dtype=bool)
