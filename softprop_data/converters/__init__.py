"""Converters: one reader per source kind, and the pipeline that syncs and writes.

``convert`` turns recordings (ROS bags, LCM logs, raw capture folders, legacy DeepSoRo folders)
into a softprop dataset; ``inspect_source`` lists what a recording holds and drafts its mapping.
"""

from __future__ import annotations

from pathlib import Path

from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo
from softprop_data.converters.inspection import SourceInspection, inspect_source
from softprop_data.converters.pipeline import ConversionResult, ConvertOptions, convert
from softprop_data.errors import ConversionError

__all__ = [
    "BadMessage",
    "ConversionResult",
    "ConvertOptions",
    "ReaderOptions",
    "SourceInspection",
    "SourceReader",
    "TopicInfo",
    "convert",
    "detect_kind",
    "inspect_source",
    "open_reader",
]


def detect_kind(path: Path) -> str:
    """The source kind of a recording, from its shape on disk."""
    if path.is_file() and path.suffix == ".bag":
        return "rosbag1"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return "rosbag2"
    if path.is_file() and (path.suffix in (".lcmlog", ".log") or path.name.startswith("lcmlog")):
        return "lcm"
    if path.is_dir() and (path / "capture.json").is_file():
        return "raw"
    if path.is_dir() and (path / "in").is_dir() and (path / "ex").is_dir():
        return "deepsoro"
    raise ConversionError(
        f"{path}: not a recording softprop-data knows (a ROS1 .bag, a ROS2 bag folder, an LCM .lcmlog, a raw capture "
        "folder with capture.json, or a legacy DeepSoRo folder with in/ and ex/); check the path"
    )


def open_reader(path: Path, kind: str | None = None, options: ReaderOptions | None = None) -> SourceReader:
    """A reader for the recording at ``path`` (``kind`` as the mapping says, else detected)."""
    kind = kind or detect_kind(path)
    if kind in ("rosbag1", "rosbag2"):
        from softprop_data.converters.ros import RosbagReader

        return RosbagReader(path, options)
    if kind == "lcm":
        from softprop_data.converters.lcm import LcmLogReader

        return LcmLogReader(path, options)
    if kind == "raw":
        from softprop_data.converters.raw import RawCaptureReader

        return RawCaptureReader(path, options)
    if kind == "deepsoro":
        from softprop_data.converters.deepsoro import DeepSoRoReader

        return DeepSoRoReader(path, options)
    raise ConversionError(
        f"{path}: source kind {kind!r} is not one softprop-data reads (rosbag1, rosbag2, lcm, raw, deepsoro)"
    )
