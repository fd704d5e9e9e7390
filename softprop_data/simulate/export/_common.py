"""What every exporter shares: checking messages against their streams, and the per-session write loop."""

from __future__ import annotations

import abc
import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from softprop_data.errors import ConversionError
from softprop_data.records.dataset import ExternalView
from softprop_data.records.messages import (
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamKind,
    StreamSpec,
)
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["SessionExporter", "StreamRecord", "export_session", "is_static_pose"]

_KINDS: dict[type, tuple[StreamKind, ...]] = {
    ImageMessage: ("image", "color"),
    DepthMessage: ("depth",),
    CloudMessage: ("cloud",),
    CameraInfoMessage: ("camera_info",),
    PoseMessage: ("pose",),
}


def is_static_pose(spec: StreamSpec) -> bool:
    """Fixed extrinsics (``/tf_static`` in ROS): role ``extrinsics:<view>``, or a pose stream of rate 0."""
    return spec.kind == "pose" and (spec.role.startswith("extrinsics:") or spec.rate_hz == 0)


@dataclass
class StreamRecord:
    """What one session's export wrote for one stream: where, as which type, how many messages."""

    spec: StreamSpec
    topic: str
    type: str
    count: int = 0
    parent_frame: str | None = None
    child_frame: str | None = None


class SessionExporter(abc.ABC):
    """Writes one session's messages into one recording (a file or a folder under the export root)."""

    def __init__(self, root: Path, session: SessionRecording, rig: RigDescription) -> None:
        self.root = root
        self.session = session
        self.rig = rig
        self._owners: dict[str, str] = {}

    @property
    @abc.abstractmethod
    def recording(self) -> str:
        """The recording's path relative to the export root, as the mapping names it."""

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def write(self, message: Message, spec: StreamSpec) -> tuple[str, str]:
        """Write one message; return the topic (channel, folder) and message type it went to."""

    @abc.abstractmethod
    def close(self) -> None: ...

    def abort(self) -> None:
        """Give up after a failure: release what is open (the export's folder is deleted anyway)."""
        with contextlib.suppress(Exception):
            self.close()

    @abc.abstractmethod
    def default_topic(self, spec: StreamSpec) -> tuple[str, str]:
        """The topic and type a stream gets when it has no message in this session."""

    def claim(self, topic: str, spec: StreamSpec, *, shared: bool = False) -> str:
        """Reserve ``topic`` for ``spec``'s stream; two streams may share it only where ``shared`` (tf_static)."""
        owner = self._owners.setdefault(topic, "*" if shared else spec.name)
        if owner != spec.name and not (shared and owner == "*"):
            raise ConversionError(
                f"session {self.session.info.id}: streams {owner!r} and {spec.name!r} both map to {topic!r}; "
                "rename one of them in CaptureHeader.streams"
            )
        return topic

    def where(self, message: Message) -> str:
        return f"session {self.session.info.id}, stream {message.stream!r} at {message.time_ns} ns"


def _check(exporter: SessionExporter, message: Message, spec: StreamSpec) -> None:
    where = exporter.where(message)
    kinds = _KINDS.get(type(message))
    if kinds is None:
        raise ConversionError(f"{where}: {type(message).__name__} is not a capture message; yield capture records")
    if spec.kind not in kinds:
        raise ConversionError(
            f"{where}: a {type(message).__name__} on a stream of kind {spec.kind!r}; "
            f"declare the stream as {' or '.join(kinds)}"
        )
    if isinstance(message.time_ns, bool) or not isinstance(message.time_ns, int | np.integer) or message.time_ns < 0:
        raise ConversionError(f"{where}: time_ns must be a non-negative integer of nanoseconds")
    if isinstance(message, ImageMessage) and not isinstance(message.image, EncodedImage):
        image = message.image
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ConversionError(f"{where}: images must be (H, W, 3) uint8 RGB arrays or EncodedImage")
    elif isinstance(message, DepthMessage):
        depth = message.depth
        if not isinstance(depth, np.ndarray) or depth.dtype != np.uint16 or depth.ndim != 2:
            raise ConversionError(
                f"{where}: depth must be an (H, W) uint16 array to be exported; "
                "convert float depth to uint16 units with a depth_scale_mm"
            )
        view = rig_view(exporter.rig, spec)
        if view is not None and message.depth_scale_mm != view.depth_scale_mm:
            raise ConversionError(
                f"{where}: depth_scale_mm {message.depth_scale_mm} differs from the rig view's "
                f"{view.depth_scale_mm}; recordings do not carry the scale, so make them agree"
            )
    elif isinstance(message, CloudMessage):
        points = np.asarray(message.points)
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise ConversionError(f"{where}: cloud points must be a finite (N, 3) array")
        if message.colors is not None and np.asarray(message.colors).shape != points.shape:
            raise ConversionError(f"{where}: cloud colors must be (N, 3) uint8, one per point")
    elif isinstance(message, CameraInfoMessage):
        if np.asarray(message.info.intrinsics).shape != (3, 3):
            raise ConversionError(f"{where}: camera info intrinsics must be a 3x3 matrix")
    elif isinstance(message, PoseMessage):
        matrix = np.asarray(message.matrix)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ConversionError(f"{where}: pose matrix must be a finite 4x4 transform")


def rig_view(rig: RigDescription, spec: StreamSpec) -> ExternalView | None:
    """The rig view a stream of role ``external:<view>`` belongs to, if any."""
    kind, _, name = spec.role.partition(":")
    if kind != "external":
        return None
    return next((view for view in rig.views if view.name == name), None)


def export_session(exporter: SessionExporter, progress: Callable[[int], None] | None) -> dict[str, StreamRecord]:
    """Stream a session's messages into ``exporter``; return what was written per stream."""
    session = exporter.session
    specs = {spec.name: spec for spec in session.header.streams}
    records: dict[str, StreamRecord] = {}
    exporter.open()
    try:
        for message in session.messages():
            spec = specs.get(message.stream)
            if spec is None:
                raise ConversionError(
                    f"{exporter.where(message)}: the stream is not in CaptureHeader.streams; list it there"
                )
            _check(exporter, message, spec)
            topic, type_name = exporter.write(message, spec)
            record = records.get(spec.name)
            if record is None:
                record = records[spec.name] = StreamRecord(spec, topic, type_name)
            elif (record.topic, record.type) != (topic, type_name):
                raise ConversionError(
                    f"{exporter.where(message)}: the stream changes from {record.type} on {record.topic} to "
                    f"{type_name} on {topic}; keep every image of a stream raw, or every one encoded"
                )
            record.count += 1
            if isinstance(message, PoseMessage) and record.parent_frame is None:
                record.parent_frame, record.child_frame = message.parent_frame, message.child_frame
            if progress is not None:
                progress(1)
    except BaseException:
        exporter.abort()
        raise
    exporter.close()
    for spec in session.header.streams:
        if spec.name not in records:
            records[spec.name] = StreamRecord(spec, *exporter.default_topic(spec))
    return records
