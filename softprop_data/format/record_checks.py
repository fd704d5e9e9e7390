"""The writer's checks of the records it is given, before anything reaches the file.

Each raises a one-line ``RecordError`` that names the destination (``where``) and says what to give.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.errors import RecordError
from softprop_data.format.checks import focal_problem, rigid_problem
from softprop_data.format.schema import FormatSchema
from softprop_data.records.dataset import (
    NAME_PATTERN,
    Body,
    ExternalView,
    InternalCamera,
    Normalization,
    SourceInfo,
)

__all__ = [
    "IMAGE_ENCODINGS",
    "check_header",
    "check_name",
    "check_normalization",
    "finite_array",
    "rigid_matrix",
]

IMAGE_ENCODINGS = ("raw", "jpeg", "png")


def check_name(kind: str, name: str, where: str) -> None:
    """A session, camera or view name that is safe as an HDF5 member name and in frame uids."""
    if not NAME_PATTERN.fullmatch(name):
        raise RecordError(
            f"{where}: {kind} name {name!r} is not allowed; use 1-64 letters, digits, '_', '.' or '-', "
            "starting with a letter or digit"
        )


def _check_unique(kind: str, names: Sequence[str], where: str) -> None:
    for name in names:
        check_name(kind, name, where)
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise RecordError(f"{where}: {kind} names {duplicates} are given twice; name each once")


def finite_array(value: Any, shape: tuple[int | None, ...], what: str, where: str) -> npt.NDArray[np.float64]:
    """``value`` as a float64 array of ``shape`` (None: any size) holding finite numbers only."""
    array = np.asarray(value)
    if (
        array.dtype.kind not in "fiu"
        or array.ndim != len(shape)
        or any(expected is not None and size != expected for size, expected in zip(array.shape, shape, strict=True))
    ):
        wanted = tuple("N" if size is None else size for size in shape)
        raise RecordError(
            f"{where}: {what} has shape {array.shape} and dtype {array.dtype}; give a numeric {wanted} array"
        )
    if not np.all(np.isfinite(array)):
        raise RecordError(f"{where}: {what} holds NaN or infinite values; remove them before writing")
    return array.astype(np.float64, copy=False)


def rigid_matrix(value: Any, what: str, where: str) -> npt.NDArray[np.float64]:
    """``value`` as a 4x4 rigid transform (orthonormal rotation, mm translation)."""
    matrix = finite_array(value, (4, 4), what, where)
    problem = rigid_problem(matrix)
    if problem is not None:
        raise RecordError(f"{where}: {what} {problem}; give a rigid transform (orthonormal rotation, mm translation)")
    return matrix


def _check_faces(value: Any, vertices: int, where: str) -> None:
    faces = np.asarray(value)
    if faces.ndim != 2 or faces.shape[1:] != (3,) or faces.dtype.kind not in "iu":
        raise RecordError(f"{where}: /body/rest_faces has shape {faces.shape}; give (F, 3) integer vertex indices")
    if faces.size and (int(faces.min()) < 0 or int(faces.max()) >= vertices):
        raise RecordError(
            f"{where}: /body/rest_faces indexes vertices outside 0..{vertices - 1} of /body/rest_shape; "
            "check the rest shape's triangles"
        )


def _check_resolution(value: tuple[int, int], what: str, where: str) -> None:
    array = np.asarray(value)
    if array.shape != (2,) or array.dtype.kind not in "iu" or np.any(array <= 0):
        raise RecordError(f"{where}: {what} resolution {value!r} must be (width, height) in positive pixels")


def check_normalization(normalization: Normalization, where: str) -> npt.NDArray[np.float64]:
    """A positive scale and a finite centre; returns the centre as float64."""
    if not (np.isfinite(normalization.scale) and normalization.scale > 0):
        raise RecordError(f"{where}: /normalization scale is {normalization.scale}; give a positive size in mm")
    return finite_array(normalization.center, (3,), "/normalization/center", where)


def _check_body(body: Body, where: str) -> None:
    if not (np.isfinite(body.size_mm) and body.size_mm > 0):
        raise RecordError(f"{where}: /body size_mm is {body.size_mm}; give the body's size in mm (> 0)")
    finite_array(body.prototype, (None, 3), "/body/prototype", where)
    if len(body.prototype) == 0:
        raise RecordError(f"{where}: /body/prototype is empty; give at least one prototype point")
    if body.rest_shape is not None:
        finite_array(body.rest_shape, (None, 3), "/body/rest_shape", where)
    if body.rest_faces is not None:
        _check_faces(body.rest_faces, 0 if body.rest_shape is None else len(body.rest_shape), where)


def _check_source(source: SourceInfo, schema: FormatSchema, where: str) -> None:
    kinds = schema.attribute("/", "source_kind").enum or ()
    if source.kind not in kinds:
        raise RecordError(f"{where}: source kind {source.kind!r} is not one of {list(kinds)}")
    if len(source.sha256) != 64 or any(char not in "0123456789abcdef" for char in source.sha256):
        raise RecordError(f"{where}: source sha256 {source.sha256!r} is not 64 lowercase hex digits")


def _check_intrinsics(value: Any, place: str) -> None:
    problem = focal_problem(finite_array(value, (3, 3), "intrinsics", place))
    if problem is not None:
        raise RecordError(f"{place}: intrinsics {problem}; give the calibrated pinhole matrix")


def _check_cameras(cameras: Sequence[InternalCamera], views: Sequence[ExternalView], where: str) -> None:
    for camera in cameras:
        place = f"{where}: /cameras/internal/{camera.name}"
        _check_intrinsics(camera.intrinsics, place)
        _check_resolution(camera.resolution, "camera", place)
        rigid_matrix(camera.pose, "pose", place)
    for view in views:
        place = f"{where}: /cameras/external/{view.name}"
        _check_intrinsics(view.intrinsics, place)
        _check_resolution(view.resolution, "view", place)
        rigid_matrix(view.extrinsics, "extrinsics", place)
        if not (np.isfinite(view.depth_scale_mm) and view.depth_scale_mm > 0):
            raise RecordError(f"{place}: depth_scale_mm is {view.depth_scale_mm}; give mm per depth unit (> 0)")


def check_header(
    where: str,
    schema: FormatSchema,
    *,
    body: Body,
    cameras: Sequence[InternalCamera],
    views: Sequence[ExternalView],
    normalization: Normalization,
    source: SourceInfo,
    image_encoding: str,
) -> None:
    """Everything a dataset writes before its first session: encoding, names, body, normalization, cameras."""
    if image_encoding not in IMAGE_ENCODINGS:
        raise RecordError(f"{where}: image_encoding {image_encoding!r}; use raw, jpeg or png")
    if not cameras or not views:
        raise RecordError(f"{where}: a dataset needs at least one internal camera and one external view")
    _check_unique("camera", [camera.name for camera in cameras], where)
    _check_unique("view", [view.name for view in views], where)
    _check_body(body, where)
    check_normalization(normalization, where)
    _check_source(source, schema, where)
    _check_cameras(cameras, views, where)
