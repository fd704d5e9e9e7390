"""Timestamped messages as a rig records them, one stream per sensor output.

A source (a ROS bag, an LCM log, a raw capture folder, the simulator) is one time-ordered
iterable of these. Times are the stamps the recording carries, in integer nanoseconds, each
in its own device clock; synchronising them into frames is a later step. Images are RGB
uint8, depth is raw sensor units (``depth_scale_mm`` mm per unit), lengths are millimetres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "CameraInfo",
    "CameraInfoMessage",
    "CaptureHeader",
    "CloudMessage",
    "DepthMessage",
    "EncodedImage",
    "ImageMessage",
    "Message",
    "PoseMessage",
    "StreamKind",
    "StreamSpec",
]

StreamKind = Literal["image", "depth", "color", "cloud", "camera_info", "pose"]


@dataclass(frozen=True)
class EncodedImage:
    """An image kept as its JPEG or PNG bytes (for example a ROS CompressedImage)."""

    data: bytes
    encoding: Literal["jpeg", "png"]


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole calibration as a camera publishes it (ROS CameraInfo without rectification)."""

    width: int
    height: int
    intrinsics: npt.NDArray[np.floating[Any]]
    distortion: npt.NDArray[np.floating[Any]] = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"


@dataclass(frozen=True)
class ImageMessage:
    """An RGB image: an internal camera's frame, or an external camera's colour registered to depth."""

    stream: str
    time_ns: int
    frame_id: str
    image: npt.NDArray[np.uint8] | EncodedImage


@dataclass(frozen=True)
class DepthMessage:
    """A depth image in sensor units: uint16 (``depth_scale_mm`` mm per unit) or float32; 0 = no return."""

    stream: str
    time_ns: int
    frame_id: str
    depth: npt.NDArray[np.uint16] | npt.NDArray[np.float32]
    depth_scale_mm: float = 1.0


@dataclass(frozen=True)
class CloudMessage:
    """A point cloud in the frame ``frame_id``, mm; ``non_finite``: the points its reader dropped for a NaN or inf."""

    stream: str
    time_ns: int
    frame_id: str
    points: npt.NDArray[np.float32]
    colors: npt.NDArray[np.uint8] | None = None
    non_finite: int = 0


@dataclass(frozen=True)
class CameraInfoMessage:
    stream: str
    time_ns: int
    frame_id: str
    info: CameraInfo


@dataclass(frozen=True)
class PoseMessage:
    """A rigid transform T_parent_child (mm), e.g. a tracked body or a static extrinsic."""

    stream: str
    time_ns: int
    parent_frame: str
    child_frame: str
    matrix: npt.NDArray[np.floating[Any]]


Message = ImageMessage | DepthMessage | CloudMessage | CameraInfoMessage | PoseMessage


@dataclass(frozen=True)
class StreamSpec:
    """What one stream carries: its name (topic or channel stem), kind, nominal rate and frame."""

    name: str
    kind: StreamKind
    frame_id: str
    rate_hz: float
    role: str  # e.g. "internal:cam0", "external:kinect0", "body_pose"


@dataclass(frozen=True)
class CaptureHeader:
    """What an export needs besides the messages: the streams, and one session's metadata."""

    session_id: str
    streams: tuple[StreamSpec, ...]
    metadata: Mapping[str, Any] = field(default_factory=dict)
