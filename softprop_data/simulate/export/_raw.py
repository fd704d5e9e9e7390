"""Raw capture folders (``schemas/raw-capture-1.0.md``): plain PNG, JSON, CSV and PLY files a lab script can write.

::

    <session>/capture.json                    format, version, session id, streams, metadata
    <session>/streams/<stream>/index.csv      one row per message, in recording order
    <session>/streams/<stream>/000000.png     RGB images (8-bit PNG), depth (16-bit PNG), or .jpg/.png as recorded
    <session>/streams/<stream>/000000.json    camera info
    <session>/streams/<stream>/000000.ply     clouds (mm)

Pose streams hold their matrices in ``index.csv`` itself.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np

from softprop_data.capture.ply import write_ply
from softprop_data.errors import ConversionError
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
from softprop_data.simulate.export._common import SessionExporter
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["INDEX_COLUMNS", "RAW_FORMAT", "RAW_VERSION", "RawExporter"]

RAW_FORMAT = "softprop-raw-capture"
RAW_VERSION = "1.0.0"
_SEGMENT = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_POSE_COLUMNS = [f"m{row}{column}" for row in range(4) for column in range(4)]

INDEX_COLUMNS: dict[StreamKind, list[str]] = {
    "image": ["time_ns", "frame_id", "file"],
    "color": ["time_ns", "frame_id", "file"],
    "depth": ["time_ns", "frame_id", "file", "depth_scale_mm"],
    "cloud": ["time_ns", "frame_id", "file"],
    "camera_info": ["time_ns", "frame_id", "file"],
    "pose": ["time_ns", "parent_frame", "child_frame", *_POSE_COLUMNS],
}
"""The columns of each stream kind's ``index.csv``."""


def stream_folder(stream: str) -> str:
    """The stream's folder below ``streams/``: its name, each ``/``-separated part a safe file name."""
    parts = stream.split("/")
    if not all(_SEGMENT.fullmatch(part) for part in parts):
        raise ConversionError(
            f"stream {stream!r} cannot name a raw capture folder: each '/'-separated part must be 1 to 64 "
            "letters, digits, '_', '.' or '-', starting with a letter or digit; rename the stream"
        )
    return "/".join(parts)


class RawExporter(SessionExporter):
    """One session as a ``<session>/`` raw capture folder."""

    def __init__(self, root: Path, session: SessionRecording, rig: RigDescription) -> None:
        super().__init__(root, session, rig)
        self.folder = root / self.recording
        self.indexes: dict[str, tuple[IO[str], Any]] = {}
        self.counts: dict[str, int] = {}

    @property
    def recording(self) -> str:
        return self.session.info.id

    def default_topic(self, spec: StreamSpec) -> tuple[str, str]:
        return self.claim(stream_folder(spec.name), spec), spec.kind

    def open(self) -> None:
        header = self.session.header
        streams = [
            {
                "name": spec.name,
                "kind": spec.kind,
                "frame_id": spec.frame_id,
                "rate_hz": float(spec.rate_hz),
                "role": spec.role,
                "folder": f"streams/{self.default_topic(spec)[0]}",
            }
            for spec in header.streams
        ]
        description = {
            "format": RAW_FORMAT,
            "version": RAW_VERSION,
            "session": self.session.info.id,
            "streams": streams,
            "metadata": dict(header.metadata),
        }
        try:
            text = json.dumps(description, indent=2, sort_keys=False)
        except (TypeError, ValueError) as error:
            raise ConversionError(
                f"session {self.session.info.id}: CaptureHeader.metadata is not JSON-serialisable ({error}); "
                "keep it to strings, numbers, booleans, lists and dicts"
            ) from error
        self.folder.mkdir()
        (self.folder / "capture.json").write_text(text + "\n", encoding="utf-8")
        for spec in header.streams:
            self._index(spec)

    def _index(self, spec: StreamSpec) -> Any:
        entry = self.indexes.get(spec.name)
        if entry is None:
            folder = self.folder / "streams" / self.default_topic(spec)[0]
            folder.mkdir(parents=True, exist_ok=True)
            stream = (folder / "index.csv").open("w", newline="", encoding="utf-8")
            writer = csv.writer(stream, lineterminator="\n")
            writer.writerow(INDEX_COLUMNS[spec.kind])
            entry = self.indexes[spec.name] = (stream, writer)
        return entry[1]

    def close(self) -> None:
        for stream, _ in self.indexes.values():
            stream.close()
        self.indexes.clear()

    def write(self, message: Message, spec: StreamSpec) -> tuple[str, str]:
        folder_name, type_name = self.default_topic(spec)
        folder = self.folder / "streams" / folder_name
        index = self._index(spec)
        sequence = self.counts.get(spec.name, 0)
        self.counts[spec.name] = sequence + 1
        stem = f"{sequence:06d}"
        time_ns = int(message.time_ns)
        if isinstance(message, ImageMessage):
            if isinstance(message.image, EncodedImage):
                name = f"{stem}.{'jpg' if message.image.encoding == 'jpeg' else 'png'}"
                (folder / name).write_bytes(message.image.data)
            else:
                name = f"{stem}.png"
                self._imwrite(folder / name, cv2.cvtColor(message.image, cv2.COLOR_RGB2BGR), message)
            index.writerow([time_ns, message.frame_id, name])
        elif isinstance(message, DepthMessage):
            name = f"{stem}.png"
            self._imwrite(folder / name, np.ascontiguousarray(message.depth, dtype=np.uint16), message)
            index.writerow([time_ns, message.frame_id, name, repr(float(message.depth_scale_mm))])
        elif isinstance(message, CameraInfoMessage):
            name = f"{stem}.json"
            info = message.info
            calibration = {
                "width": int(info.width),
                "height": int(info.height),
                "intrinsics": np.asarray(info.intrinsics, dtype=np.float64).reshape(3, 3).tolist(),
                "distortion": np.asarray(info.distortion, dtype=np.float64).reshape(-1).tolist(),
                "distortion_model": info.distortion_model,
            }
            (folder / name).write_text(json.dumps(calibration, indent=2) + "\n", encoding="utf-8")
            index.writerow([time_ns, message.frame_id, name])
        elif isinstance(message, CloudMessage):
            name = f"{stem}.ply"
            write_ply(folder / name, message.points, colors=message.colors)
            index.writerow([time_ns, message.frame_id, name])
        elif isinstance(message, PoseMessage):
            values = np.asarray(message.matrix, dtype=np.float64).reshape(-1)
            index.writerow([time_ns, message.parent_frame, message.child_frame, *(repr(float(v)) for v in values)])
        else:  # pragma: no cover - the common checks refuse other records
            raise ConversionError(f"{self.where(message)}: cannot write {type(message).__name__} to a raw capture")
        return folder_name, type_name

    def _imwrite(self, path: Path, pixels: Any, message: Message) -> None:
        try:
            written = cv2.imwrite(str(path), pixels)
        except cv2.error as error:
            raise ConversionError(f"{self.where(message)}: OpenCV could not write {path} ({error})") from error
        if not written:
            raise ConversionError(f"{self.where(message)}: OpenCV could not write {path}; check the disk")
