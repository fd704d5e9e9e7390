"""The rest baseline: the undeformed body, cut to what each view could see of it.

A floor of its own, scored like any submission: the rest surface (``/body/rest_shape`` with
``/body/rest_faces``, sampled by area at ``REST_SAMPLES`` points with a fixed seed; without faces,
the rest vertices, or else the prototype) is kept, per frame and view, where the visible protocol's
test (``metrics.visible_points``) says the view sees it: with the view's body pose (extrinsics and
the frame's T_world_body) and the frame's pixel classes (or 1.0 visibility mask). Where the frame
stores no pixel classes (a public file's hidden frames) only the frustum and the rest shape's own
self-occlusion cut it; where the pose is invalid, or no sample is visible, the whole rest surface is
the prediction. It fits nothing and reads no cloud: only poses, calibration and pixel classes.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics.distances import KDTree
from softprop_data.metrics.oracle import poisson_spacing, sample_surface_and_area
from softprop_data.metrics.visibility import neighbour_spacing, visible_points

__all__ = ["REST_SAMPLES", "RestShape", "rest_predictions", "rest_shape"]

REST_SAMPLES = 4096
REST_SEED = 0

Clouds = dict[str, npt.NDArray[np.float32]]


class RestShape:
    """The rest surface's points (body frame, mm) and their spacing, for the visibility test."""

    def __init__(self, points: npt.NDArray[np.float64], spacing_mm: float) -> None:
        self.points = points
        self.spacing_mm = spacing_mm

    @property
    def stored_floats(self) -> int:
        return int(self.points.size)


def rest_shape(dataset: SoftPropDataset) -> RestShape:
    """The rest surface sampled by area (or the rest vertices, or the prototype, where there is no mesh)."""
    body = dataset.body
    if body.rest_shape is not None and body.rest_faces is not None and len(body.rest_faces):
        samples, area = sample_surface_and_area(body.rest_shape, body.rest_faces, REST_SAMPLES, REST_SEED)
        return RestShape(np.asarray(samples, np.float64), poisson_spacing(area, REST_SAMPLES))
    shape = body.rest_shape if body.rest_shape is not None else body.prototype
    points = np.asarray(shape, dtype=np.float64)
    return RestShape(points, neighbour_spacing(KDTree(points)))


def _mask(dataset: SoftPropDataset, view: str, index: int) -> npt.NDArray[np.uint8] | npt.NDArray[np.bool_] | None:
    cloud = dataset.view_cloud(view, index)
    if cloud is None:
        return None
    return cloud.pixel_class if cloud.pixel_class is not None else cloud.visibility


def rest_predictions(dataset: SoftPropDataset, rest: RestShape, indices: Sequence[int]) -> Iterator[Clouds]:
    """Per frame of ``indices``, per view, the rest surface's part the view sees (see the module doc)."""
    view_body = {name: np.linalg.inv(np.asarray(view.extrinsics, np.float64)) for name, view in dataset.views.items()}
    poses: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]] | None] = {}
    whole = rest.points.astype(np.float32)
    for index in indices:
        ref = dataset.frame_ref(index)
        if ref.session not in poses:
            found = dataset.session_poses(ref.session)
            poses[ref.session] = None if found is None else (np.asarray(found[0], np.float64), np.asarray(found[1]))
        pose = poses[ref.session]
        world_body = np.eye(4) if pose is None else pose[0][ref.local_index] if pose[1][ref.local_index] else None
        clouds: Clouds = {}
        for name, view in dataset.views.items():
            if world_body is None:
                clouds[name] = whole
                continue
            seen = visible_points(
                rest.points,
                view_body[name] @ world_body,
                np.asarray(view.intrinsics, np.float64),
                _mask(dataset, name, index),
                rest.spacing_mm,
                resolution=view.resolution,
            )
            clouds[name] = whole[seen] if seen.any() else whole
        yield clouds
