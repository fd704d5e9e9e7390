"""Reads of a slice of one session: clouds with their masks, truth and body poses, one HDF5 read per member.

``SoftPropDataset`` reads through this for ``view_cloud``, ``view_clouds``, ``truth``, ``truth_block`` and
``session_poses``. Files are untrusted: every member's shape and dtype is checked against the session's
frame count, the view's resolution and ``/body/rest_shape`` before anything is read, every read is
bounded (``check_rows``; a slice too large for one read is read in parts), and what is read is checked
(finite points and truth, pixel classes 0..3, rigid valid poses). Each refusal is one ``SchemaError``
line naming the file and the HDF5 path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.errors import DatasetError, SchemaError
from softprop_data.format.checks import RIGID_TOLERANCE, rigid_problem
from softprop_data.format.hdf5 import Members
from softprop_data.format.safety import MAX_READ_BYTES, check_rows
from softprop_data.records.dataset import Body, ExternalView, PixelClass, ViewCloud

__all__ = ["PoseBlock", "SessionReads", "TruthBlock"]

TruthBlock = tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]
"""Vertices (n, R, 3) float32 mm in the body frame, and whether each frame's truth is in the file (n,)."""
PoseBlock = tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]
"""T_world_body (F, 4, 4) float64 per frame, and whether it was measured (F,)."""

_MASKS = {"visibility": np.dtype(np.bool_), "pixel_class": np.dtype(np.uint8)}


class SessionReads:
    """Checked slice reads of one open softprop file; ``uid`` names a frame by session and local index."""

    def __init__(self, path: Path, members: Members, uid: Callable[[str, int], str]) -> None:
        self.path = path
        self.where = str(path)
        self.members = members
        self.uid = uid

    def wrong(self, member: str, problem: str) -> SchemaError:
        return SchemaError(f"{self.path}: {member} {problem}; run softprop-data validate {self.path}")

    def _range(self, session: str, frames: int, start: int, stop: int) -> None:
        if not 0 <= start <= stop <= frames:
            raise IndexError(f"{self.path}: frames {start}..{stop} of session {session!r}, which has {frames}")

    # -- clouds and masks -----------------------------------------------------------------

    def mask_dataset(self, base: str, name: str, view: ExternalView, frames: int) -> h5py.Dataset | None:
        """``{base}/visibility`` or ``{base}/pixel_class`` if stored, checked against the view's resolution."""
        if name not in self.members.group(base):
            return None
        dataset = self.members.dataset(f"{base}/{name}")
        width, height = view.resolution
        dtype = _MASKS[name]
        if dataset.shape != (frames, height, width) or dataset.dtype != dtype:
            raise self.wrong(
                f"{base}/{name}",
                f"is a mask of the wrong shape: {dataset.dtype} {dataset.shape}, not ({frames}, {height}, {width}) "
                f"{dtype.name} (the session's frames by view {view.name!r}'s {width}x{height} resolution)",
            )
        return dataset

    def masks(self, dataset: h5py.Dataset, start: int, stop: int) -> npt.NDArray[Any]:
        """Rows ``start:stop`` of a mask dataset checked by ``mask_dataset``; pixel classes must be 0..3."""
        check_rows(dataset, stop - start, self.where, DatasetError)
        values = np.asarray(dataset[start:stop])
        if dataset.dtype == np.uint8 and values.size and int(values.max()) > max(PixelClass):
            bad = start + int(np.flatnonzero(values.reshape(len(values), -1).max(axis=1) > max(PixelClass))[0])
            raise self.wrong(
                f"{dataset.name}[{bad}]", f"holds pixel class {int(values.max())}; classes are 0..{max(PixelClass)}"
            )
        return values

    def view_clouds(
        self, session: str, view: ExternalView, frames: int, start: int, stop: int, colors: bool
    ) -> list[ViewCloud | None]:
        """Frames ``start:stop`` of one view of one session: one read of the points, one of each mask."""
        self._range(session, frames, start, stop)
        base = f"/sessions/{session}/clouds/{view.name}"
        present_set = self.members.dataset(f"{base}/present")
        offsets_set = self.members.dataset(f"{base}/offsets")
        points_set = self.members.dataset(f"{base}/points")
        if present_set.shape != (frames,) or present_set.dtype != np.bool_:
            raise self.wrong(f"{base}/present", f"is {present_set.dtype} {present_set.shape}, not ({frames},) bool")
        if offsets_set.shape != (frames + 1,) or offsets_set.dtype.kind not in "iu":
            raise self.wrong(f"{base}/offsets", f"is {offsets_set.dtype} {offsets_set.shape}, not ({frames + 1},) int")
        if points_set.ndim != 2 or points_set.shape[1] != 3 or points_set.dtype.kind != "f":
            raise self.wrong(f"{base}/points", f"is {points_set.dtype} {points_set.shape}, not (P, 3) float xyz")
        color_set = self._colors(base, points_set.shape[0]) if colors else None
        masks = {name: self.mask_dataset(base, name, view, frames) for name in _MASKS}
        offsets = np.asarray(offsets_set[start : stop + 1], dtype=np.int64)
        if offsets[0] < 0 or np.any(np.diff(offsets) < 0) or offsets[-1] > points_set.shape[0]:
            raise self.wrong(
                f"{base}/offsets",
                f"gives frames {start}..{stop} rows {int(offsets[0])}..{int(offsets[-1])} of {points_set.shape[0]}",
            )
        frame_bytes = sum(int(np.prod(d.shape[1:])) * d.dtype.itemsize for d in masks.values() if d is not None)
        rows = int(offsets[-1] - offsets[0])
        if stop - start > 1 and rows * 15 + (stop - start) * frame_bytes > MAX_READ_BYTES:
            middle = (start + stop) // 2  # too much for one read: two halves
            return self.view_clouds(session, view, frames, start, middle, colors) + self.view_clouds(
                session, view, frames, middle, stop, colors
            )
        present = np.asarray(present_set[start:stop])
        first = int(offsets[0])
        check_rows(points_set, rows, self.where, DatasetError)
        points = np.asarray(points_set[first : first + rows])
        finite = np.isfinite(points).all(axis=1)
        if not finite.all():
            frame = start + int(np.searchsorted(offsets, first + int(np.flatnonzero(~finite)[0]), side="right")) - 1
            raise SchemaError(
                f"{self.path}: {base}/points: frame {self.uid(session, frame)} holds NaN or infinite ground-truth "
                f"points; run softprop-data validate {self.path}"
            )
        point_colors = None if color_set is None else np.asarray(color_set[first : first + rows])
        read = {name: None if d is None else self.masks(d, start, stop) for name, d in masks.items()}
        clouds: list[ViewCloud | None] = []
        for position in range(stop - start):
            if not present[position]:
                clouds.append(None)
                continue
            own = slice(int(offsets[position]) - first, int(offsets[position + 1]) - first)
            classes = None if read["pixel_class"] is None else read["pixel_class"][position]
            visible = read["visibility"][position] if read["visibility"] is not None else None
            if visible is None and classes is not None:
                visible = classes == PixelClass.BODY
            clouds.append(ViewCloud(points[own], None if point_colors is None else point_colors[own], visible, classes))
        return clouds

    def _colors(self, base: str, rows: int) -> h5py.Dataset | None:
        if "colors" not in self.members.group(base):
            return None
        dataset = self.members.dataset(f"{base}/colors")
        if dataset.shape != (rows, 3) or dataset.dtype != np.uint8:
            raise self.wrong(f"{base}/colors", f"is {dataset.dtype} {dataset.shape}, not ({rows}, 3) uint8 RGB")
        return dataset

    # -- truth ------------------------------------------------------------------------------

    def truth_block(self, session: str, body: Body, frames: int, start: int, stop: int) -> TruthBlock | None:
        """Frames ``start:stop`` of the session's truth, or None where the session stores none."""
        base = f"/sessions/{session}"
        if "truth" not in self.members.group(base):
            return None
        self._range(session, frames, start, stop)
        if body.rest_shape is None or body.rest_faces is None:
            raise self.wrong(f"{base}/truth", "is stored but /body/rest_shape or /body/rest_faces is missing")
        vertices = self.members.dataset(f"{base}/truth/vertices")
        present = self.members.dataset(f"{base}/truth/present")
        count = len(body.rest_shape)
        if vertices.shape != (frames, count, 3) or vertices.dtype.kind != "f":
            raise self.wrong(
                f"{base}/truth/vertices",
                f"is {vertices.dtype} {vertices.shape}, not ({frames}, {count}, 3) float: per frame the vertices "
                "of /body/rest_shape",
            )
        if present.shape != (frames,) or present.dtype != np.bool_:
            raise self.wrong(f"{base}/truth/present", f"is {present.dtype} {present.shape}, not ({frames},) bool")
        highest = int(np.max(body.rest_faces, initial=-1))
        if highest >= count:
            raise self.wrong(
                f"{base}/truth/vertices",
                f"holds {count} vertices per frame but /body/rest_faces indexes vertex {highest}",
            )
        if stop - start > 1 and (stop - start) * count * 3 * vertices.dtype.itemsize > MAX_READ_BYTES:
            middle = (start + stop) // 2
            halves = [self.truth_block(session, body, frames, *part) for part in ((start, middle), (middle, stop))]
            return (
                np.concatenate([half[0] for half in halves if half is not None]),
                np.concatenate([half[1] for half in halves if half is not None]),
            )
        check_rows(vertices, stop - start, self.where, DatasetError)
        values = np.asarray(vertices[start:stop], dtype=np.float32)
        finite = np.isfinite(values).reshape(len(values), -1).all(axis=1)
        if not finite.all():
            frame = start + int(np.flatnonzero(~finite)[0])
            raise self.wrong(
                f"{base}/truth/vertices", f"holds NaN or infinite values in frame {self.uid(session, frame)}"
            )
        return values, np.asarray(present[start:stop])

    # -- poses ------------------------------------------------------------------------------

    def session_poses(self, session: str, frames: int) -> PoseBlock | None:
        """Every frame's T_world_body and valid flag, or None where the session stores no pose."""
        base = f"/sessions/{session}"
        if "pose" not in self.members.group(base):
            return None
        matrix_set = self.members.dataset(f"{base}/pose/matrix")
        valid_set = self.members.dataset(f"{base}/pose/valid")
        if matrix_set.shape != (frames, 4, 4) or matrix_set.dtype.kind != "f":
            raise self.wrong(f"{base}/pose/matrix", f"is {matrix_set.dtype} {matrix_set.shape}, not ({frames}, 4, 4)")
        if valid_set.shape != (frames,) or valid_set.dtype != np.bool_:
            raise self.wrong(f"{base}/pose/valid", f"is {valid_set.dtype} {valid_set.shape}, not ({frames},) bool")
        check_rows(matrix_set, frames, self.where, DatasetError)
        matrices = np.asarray(matrix_set[()], dtype=np.float64)
        valid = np.asarray(valid_set[()])
        bad = _first_non_rigid(matrices, valid)
        if bad is not None:
            problem = rigid_problem(matrices[bad]) or "is not rigid"
            raise self.wrong(f"{base}/pose/matrix[{bad}]", f"{problem}; a valid pose must be a rigid transform")
        return matrices, valid


def _first_non_rigid(matrices: npt.NDArray[np.float64], valid: npt.NDArray[np.bool_]) -> int | None:
    """The first valid frame whose matrix is not rigid (the test of ``rigid_problem``, for all frames at once)."""
    if not np.all(np.isfinite(matrices)):
        return int(np.flatnonzero(~np.isfinite(matrices).reshape(len(matrices), -1).all(axis=1))[0])
    if not valid.any():
        return None
    rotation = matrices[:, :3, :3]
    orthonormal = np.abs(np.einsum("nji,njk->nik", rotation, rotation) - np.eye(3)).max(axis=(1, 2))
    last_row = np.abs(matrices[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    determinant = np.abs(np.linalg.det(rotation) - 1.0)
    tolerance = RIGID_TOLERANCE * (1 + 1e-9)
    bad = valid & ((orthonormal > tolerance) | (last_row > tolerance + 1e-8) | (determinant > tolerance))
    return int(np.flatnonzero(bad)[0]) if bad.any() else None
