"""Plain records that go into a softprop file and come back out of it.

The writer takes them, the reader returns them: serialize and deserialize are symmetric.
Lengths are millimetres, times are integer nanoseconds, images are RGB uint8.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.records.messages import EncodedImage

__all__ = [
    "NAME_PATTERN",
    "Body",
    "BodyPose",
    "EncodedImage",
    "ExternalView",
    "Frame",
    "Image",
    "InternalCamera",
    "Normalization",
    "PixelClass",
    "Registration",
    "SessionInfo",
    "SourceInfo",
    "ViewCloud",
    "frame_uid",
]

FloatArray = npt.NDArray[np.floating[Any]]
Deformation = Literal["free", "compliant"]
PoseSource = Literal["tag", "tf", "static", "simulator"]
Encoding = Literal["raw", "jpeg", "png"]

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""Names of sessions, cameras and views: safe as HDF5 member names and in frame uids."""


def frame_uid(session_id: str, index: int) -> str:
    """The stable uid of frame ``index`` of a session: ``<session_id>/<index:06d>``."""
    return f"{session_id}/{index:06d}"


@dataclass(frozen=True)
class Normalization:
    """Maps normalized [-1, 1] coordinates to millimetres: ``mm = normalized * scale + center``."""

    center: FloatArray
    scale: float

    def to_mm(self, normalized: FloatArray) -> FloatArray:
        return np.asarray(normalized, dtype=np.float64) * self.scale + self.center

    def to_normalized(self, millimetres: FloatArray) -> FloatArray:
        return (np.asarray(millimetres, dtype=np.float64) - self.center) / self.scale

    @classmethod
    def enclosing(cls, points: FloatArray, margin: float = 1.05) -> Normalization:
        """The cube around ``points`` (mm), enlarged by ``margin``, mapped to [-1, 1]."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        low, high = points.min(axis=0), points.max(axis=0)
        center = (low + high) / 2.0
        scale = float(np.max(high - low) / 2.0 * margin) or 1.0
        return cls(center=center, scale=scale)


@dataclass(frozen=True)
class Body:
    """The soft body: its name, characteristic size (mm), decoder prototype and rest shape."""

    name: str
    size_mm: float
    prototype: FloatArray
    rest_shape: FloatArray | None = None
    rest_faces: npt.NDArray[np.integer[Any]] | None = None


@dataclass(frozen=True)
class InternalCamera:
    """A camera inside the body. ``pose`` is T_body_camera (mm); ``resolution`` is (width, height)."""

    name: str
    intrinsics: FloatArray
    resolution: tuple[int, int]
    pose: FloatArray
    distortion: FloatArray = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"


@dataclass(frozen=True)
class Registration:
    """How an external view's extrinsics were found."""

    method: str
    fitness: float | None = None
    rmse_mm: float | None = None


@dataclass(frozen=True)
class ExternalView:
    """An outside depth camera. ``extrinsics`` is T_world_view (mm); ``resolution`` is (width, height)."""

    name: str
    intrinsics: FloatArray
    resolution: tuple[int, int]
    extrinsics: FloatArray
    depth_scale_mm: float = 1.0
    distortion: FloatArray | None = None
    registration: Registration = field(default_factory=lambda: Registration("identity"))


@dataclass(frozen=True)
class SessionInfo:
    """One recording session's metadata."""

    id: str
    deformation: Deformation
    operator: str = ""
    date: str = ""
    notes: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SourceInfo:
    """What a dataset was made from: a kind from the schema's enum and a sha256 of the source."""

    kind: str
    sha256: str
    name: str | None = None


Image = npt.NDArray[np.uint8] | EncodedImage


class PixelClass(IntEnum):
    """What a view's depth pixel saw (format 1.1, ``clouds/{view}/pixel_class``).

    ``BACKGROUND``: no return, or a return behind the body (curtain, wall): a predicted point
    projecting there is visible, so overshooting the silhouette is charged. ``BODY``: the body.
    ``OCCLUDER``: a return in front of the body that is not the body (hands, forearms, tools):
    what lies behind it was hidden. ``UNKNOWN``: not the body, but whether background or occluder
    is not known (what ``migrate`` makes of a 1.0 boolean ``visibility`` mask's false pixels);
    scoring treats it like an occluder.
    """

    BACKGROUND = 0
    BODY = 1
    OCCLUDER = 2
    UNKNOWN = 3


@dataclass(frozen=True)
class ViewCloud:
    """One view's partial cloud in one frame, in the body frame (mm).

    ``visibility`` is the (height, width) mask of depth pixels that saw the body (format 1.0);
    ``pixel_class`` (format 1.1) is the (height, width) uint8 :class:`PixelClass` of every depth
    pixel, which supersedes it: where only ``pixel_class`` is stored, readers derive
    ``visibility = pixel_class == BODY``.
    """

    points: FloatArray
    colors: npt.NDArray[np.uint8] | None = None
    visibility: npt.NDArray[np.bool_] | None = None
    pixel_class: npt.NDArray[np.uint8] | None = None


@dataclass(frozen=True)
class BodyPose:
    """T_world_body for one frame, with where it came from and how well it was measured."""

    matrix: FloatArray
    source: PoseSource
    valid: bool = True
    reprojection_error_px: float = float("nan")
    tags_seen: tuple[int, ...] = ()


@dataclass(frozen=True)
class Frame:
    """One synchronised instant: every internal camera's image, the views captured, the body pose."""

    time_ns: int
    images: Mapping[str, Image]
    clouds: Mapping[str, ViewCloud]
    pose: BodyPose | None = None
    truth: FloatArray | None = None  # (R, 3) noiseless deformed rest-shape vertices, body frame (mm); format 1.1
