"""What a simulated (or any) rig recording hands to an exporter: the rig, and sessions of messages.

The simulator builds these; the exporters in ``softprop_data.simulate.export`` write them as a real
rig would have recorded them (raw folders, ROS bags, LCM logs), with a mapping file beside them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import ExternalView, InternalCamera, Normalization, SessionInfo
from softprop_data.records.messages import CaptureHeader, Message

__all__ = ["RigDescription", "SessionRecording", "TagLayout"]


@dataclass(frozen=True)
class TagLayout:
    """Fiducial tags fixed on the body: family, edge length (mm), and T_body_tag per tag id."""

    family: str
    size_mm: float
    poses: Mapping[int, npt.NDArray[np.floating[Any]]]


@dataclass(frozen=True)
class RigDescription:
    """Everything about the rig a converter needs that the recorded streams do not carry."""

    body_name: str
    body_size_mm: float
    prototype: npt.NDArray[np.float32]  # (M, 3) mm, body frame
    normalization: Normalization
    cameras: tuple[InternalCamera, ...]  # pose = T_body_camera
    views: tuple[ExternalView, ...]  # extrinsics = T_world_view
    pose_source: Literal["static", "tag"]
    static_body_pose: npt.NDArray[np.float64] | None = None  # T_world_body where pose_source == "static"
    tags: TagLayout | None = None  # where pose_source == "tag"
    rest_shape: npt.NDArray[np.float32] | None = None
    rest_faces: npt.NDArray[np.int32] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SessionRecording:
    """One recording session: its metadata, its streams, and its messages in stamp order."""

    info: SessionInfo
    header: CaptureHeader
    messages: Callable[[], Iterator[Message]]  # a fresh, time-ordered iterator at each call
