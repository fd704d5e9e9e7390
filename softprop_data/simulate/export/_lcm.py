"""LCM event logs of the project's own types (``schemas/lcm/``, generated into ``softprop_data.lcmtypes``).

One channel per stream, the stream name upper-cased (``cam0/image`` -> ``CAM0_IMAGE``). Each
event's time is the message stamp in microseconds; the message itself carries the full stamp in
nanoseconds (``timestamp_ns``). Lengths stay in millimetres.
"""

from __future__ import annotations

import re
from pathlib import Path

import lcm
import numpy as np

from softprop_data.errors import ConversionError
from softprop_data.lcmtypes.softprop import camera_info_t, cloud_t, depth_t, image_t, pose_t
from softprop_data.records.messages import (
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamSpec,
)
from softprop_data.simulate.export._common import SessionExporter
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["LcmExporter", "lcm_channel"]

_TYPES = {
    "image": "softprop.image_t",
    "color": "softprop.image_t",
    "depth": "softprop.depth_t",
    "cloud": "softprop.cloud_t",
    "camera_info": "softprop.camera_info_t",
    "pose": "softprop.pose_t",
}


def lcm_channel(stream: str) -> str:
    """A stream name as an LCM channel: ``kinect0/depth`` -> ``KINECT0_DEPTH``."""
    return re.sub(r"[^A-Z0-9_]", "_", stream.strip("/").upper())


def _rows(matrix: object, rows: int, columns: int) -> list[list[float]]:
    return [[float(value) for value in row] for row in np.asarray(matrix, dtype=np.float64).reshape(rows, columns)]


class LcmExporter(SessionExporter):
    """One session as ``<session>.lcmlog``."""

    def __init__(self, root: Path, session: SessionRecording, rig: RigDescription) -> None:
        super().__init__(root, session, rig)
        self.path = root / self.recording
        self.log: lcm.EventLog | None = None

    @property
    def recording(self) -> str:
        return f"{self.session.info.id}.lcmlog"

    def open(self) -> None:
        self.log = lcm.EventLog(str(self.path), "w", overwrite=True)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None

    def default_topic(self, spec: StreamSpec) -> tuple[str, str]:
        return self.claim(lcm_channel(spec.name), spec), _TYPES[spec.kind]

    def write(self, message: Message, spec: StreamSpec) -> tuple[str, str]:
        channel, type_name = self.default_topic(spec)
        time_ns = int(message.time_ns)
        event: image_t | depth_t | camera_info_t | cloud_t | pose_t
        if isinstance(message, ImageMessage):
            event = image_t()
            event.frame_id = message.frame_id
            if isinstance(message.image, EncodedImage):
                event.encoding, event.data = message.image.encoding, message.image.data
            else:
                event.height, event.width = message.image.shape[:2]
                event.encoding, event.data = "rgb8", np.ascontiguousarray(message.image).tobytes()
            event.size = len(event.data)
        elif isinstance(message, DepthMessage):
            event = depth_t()
            event.frame_id = message.frame_id
            event.height, event.width = message.depth.shape
            event.encoding = "16UC1"
            event.depth_scale_mm = float(message.depth_scale_mm)
            event.data = np.ascontiguousarray(message.depth, dtype="<u2").tobytes()
            event.size = len(event.data)
        elif isinstance(message, CameraInfoMessage):
            event = camera_info_t()
            event.frame_id = message.frame_id
            event.width, event.height = int(message.info.width), int(message.info.height)
            event.intrinsics = _rows(message.info.intrinsics, 3, 3)
            event.distortion_model = message.info.distortion_model
            event.distortion = [float(value) for value in np.asarray(message.info.distortion).reshape(-1)]
            event.num_distortion = len(event.distortion)
        elif isinstance(message, CloudMessage):
            event = cloud_t()
            event.frame_id = message.frame_id
            points = np.asarray(message.points, dtype=np.float32).reshape(-1, 3)
            event.num_points = len(points)
            event.xyz = points.reshape(-1).tolist()
            event.num_coordinates = len(event.xyz)
            if message.colors is not None:
                event.rgb = np.asarray(message.colors, dtype=np.uint8).tobytes()
                event.num_color_bytes = len(event.rgb)
        elif isinstance(message, PoseMessage):
            event = pose_t()
            event.parent_frame, event.child_frame = message.parent_frame, message.child_frame
            event.matrix = _rows(message.matrix, 4, 4)
        else:  # pragma: no cover - the common checks refuse other records
            raise ConversionError(f"{self.where(message)}: cannot write {type(message).__name__} to an LCM log")
        event.timestamp_ns = time_ns
        event.utime = time_ns // 1000
        if self.log is None:
            raise ConversionError(f"{self.where(message)}: the LCM log is not open; call open() first")
        self.log.write_event(event.utime, channel, event.encode())
        return channel, type_name
