"""Where each external view saw the body, frame by frame: what ``--target body`` needs to place a
whole-body prediction in the views, as the scoring's visible protocol does (docs/scoring.md).

``T_view_body = inv(T_world_view) @ T_world_body``. A session that records no pose has its body
frame as the rig frame (identity), as the reader and the scoring take it. Refused, before anything
is trained: a frame whose recorded pose is invalid, and a view stored without a mask
(``pixel_class``, or format 1.0's ``visibility``), since nothing would then say which predicted
points that view could have seen.

Which predicted points a view sees (``Placer.visible``) is the scoring's test,
:func:`softprop_data.metrics.visibility.visible_points`, on the prediction in millimetres with the
spacing of its own k-d tree, under no gradient: the loss learns from the points, not the mask.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics.distances import KDTree
from softprop_data.metrics.visibility import neighbour_spacing, visible_points
from softprop_data.models.errors import ModelError
from softprop_data.scoring.inputs import Poses, session_of, session_poses

__all__ = ["PlacementError", "Placer", "ViewCamera", "body_poses", "check_masks", "sessions_of", "view_cameras"]

_MASKS = ("pixel_class", "visibility")


class PlacementError(ModelError):
    """A whole-body target cannot be placed in the views: a frame without a valid pose, a view without a mask."""


@dataclass(frozen=True)
class ViewCamera:
    """One external view's fixed geometry: T_view_world (the inverse of its extrinsics), intrinsics, resolution."""

    name: str
    view_world: npt.NDArray[np.float64]  # (4, 4)
    intrinsics: npt.NDArray[np.float64]  # (3, 3)
    resolution: tuple[int, int]  # (width, height)


def view_cameras(dataset: SoftPropDataset) -> tuple[ViewCamera, ...]:
    """The dataset's external views, in its order; ``PlacementError`` where it has none."""
    if not dataset.views:
        raise PlacementError(
            f"{dataset.path}: /cameras/external lists no view, so there is nothing to place a whole-body "
            "prediction in; add the views' calibration, or train with --target views"
        )
    return tuple(
        ViewCamera(
            name,
            np.linalg.inv(np.asarray(view.extrinsics, dtype=np.float64)),
            np.asarray(view.intrinsics, dtype=np.float64),
            (int(view.resolution[0]), int(view.resolution[1])),
        )
        for name, view in dataset.views.items()
    )


def sessions_of(dataset: SoftPropDataset, indices: Sequence[int]) -> list[tuple[str, int]]:
    """(session id, local index) of each global index, as the scoring locates them."""
    locate = session_of(dataset)
    return [locate(index) for index in indices]


def body_poses(dataset: SoftPropDataset, indices: Sequence[int], uids: Sequence[str]) -> npt.NDArray[np.float64]:
    """T_world_body (N, 4, 4) of the frames ``indices`` (uids ``uids``, for the message); identity where
    the session records no pose; ``PlacementError`` naming the first frame whose pose is invalid."""
    located = sessions_of(dataset, indices)
    poses: dict[str, Poses | None] = {}
    found = np.tile(np.eye(4), (len(indices), 1, 1))
    for row, (session, local) in enumerate(located):
        if session not in poses:
            poses[session] = session_poses(dataset, session)  # read once, as the scoring reads it
        block = poses[session]
        if block is None:
            continue
        if not bool(block[1][local]):
            raise PlacementError(
                f"{dataset.path}: /sessions/{session}/pose/valid is false for frame {uids[row]}: a whole-body "
                "prediction cannot be placed in the views without the body's pose; train with --target views, "
                "or leave such frames out of the split"
            )
        found[row] = block[0][local]
    return found


def check_masks(dataset: SoftPropDataset, indices: Sequence[int], uids: Sequence[str]) -> None:
    """``PlacementError`` naming the first of these frames (uids ``uids``) whose view has a cloud but its session
    stores that view without a mask (a view absent from a whole session has no mask column, and needs none)."""
    located = sessions_of(dataset, indices)
    for session in dict.fromkeys(session for session, _ in located):
        for view in dataset.views:
            if set(_MASKS) & dataset.cloud_members(session, view):
                continue
            for row, (frame_session, _) in enumerate(located):
                if frame_session == session and dataset.cloud_size(view, indices[row]) > 0:
                    raise PlacementError(
                        f"{dataset.path}: /sessions/{session}/clouds/{view} stores no pixel_class or visibility "
                        f"mask, but frame {uids[row]} has a cloud there: nothing says which predicted points that "
                        "view could see; train with --target views"
                    )


@dataclass(frozen=True)
class Placer:
    """The views' geometry and the training file's normalisation: which predicted points each view sees."""

    cameras: tuple[ViewCamera, ...]
    center: npt.NDArray[np.float64]  # (3,) mm
    scale: float  # mm per normalised unit

    def visible(
        self,
        prediction: npt.NDArray[np.floating],
        view_body: npt.NDArray[np.float64],
        masks: Sequence[Sequence[npt.NDArray[Any] | None]],
        present: npt.NDArray[np.bool_],
    ) -> npt.NDArray[np.bool_]:
        """(B, V, P): for normalised predictions (B, P, 3), each frame's T_view_body (B, V, 4, 4), its views'
        masks and presence (B, V), whether the view could have seen each predicted point."""
        batch, points = prediction.shape[0], prediction.shape[1]
        seen = np.zeros((batch, len(self.cameras), points), dtype=np.bool_)
        for row in range(batch):
            millimetres = np.asarray(prediction[row], dtype=np.float64) * self.scale + self.center
            spacing = neighbour_spacing(KDTree(millimetres))
            for column, camera in enumerate(self.cameras):
                if present[row, column]:
                    seen[row, column] = visible_points(
                        millimetres,
                        view_body[row, column],
                        camera.intrinsics,
                        masks[row][column],
                        spacing,
                        resolution=camera.resolution,
                    )
        return seen
