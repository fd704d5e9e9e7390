"""Which reader reads a recording: its source kind from its shape on disk, and the reader of each kind."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from softprop_data.capture.mapping import CaptureMapping
from softprop_data.converters.base import ReaderOptions, SourceReader
from softprop_data.converters.deepsoro import DeepSoRoReader, is_deepsoro_folder, nominal_intrinsics
from softprop_data.converters.raw import RawCaptureReader, RawPattern
from softprop_data.errors import ConversionError

__all__ = ["detect_kind", "open_reader", "open_session_reader"]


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
    if is_deepsoro_folder(path):
        return "deepsoro"
    raise ConversionError(
        f"{path}: not a recording softprop-data knows (a ROS1 .bag, a ROS2 bag folder, an LCM .lcmlog, a raw capture "
        "folder with capture.json, or a legacy DeepSoRo folder with in/ and ex/); check the path"
    )


def open_reader(
    path: Path, kind: str | None = None, options: ReaderOptions | None = None, *, type_paths: Sequence[Path] = ()
) -> SourceReader:
    """A reader for the recording at ``path`` (``kind`` as the mapping says, else detected).

    ``type_paths``: ``.lcm`` type files (or folders) an LCM log's own channels are decoded with.
    """
    kind = kind or detect_kind(path)
    if kind in ("rosbag1", "rosbag2"):
        from softprop_data.converters.ros import RosbagReader

        return RosbagReader(path, options)
    if kind == "lcm":
        from softprop_data.converters.lcm import LcmLogReader

        return LcmLogReader(path, options, type_paths=type_paths)
    if kind == "raw":
        return RawCaptureReader(path, options)
    if kind == "deepsoro":
        return DeepSoRoReader(path, options)
    raise ConversionError(
        f"{path}: source kind {kind!r} is not one softprop-data reads (rosbag1, rosbag2, lcm, raw, deepsoro)"
    )


def open_session_reader(
    path: Path, mapping: CaptureMapping, options: ReaderOptions, raw_pattern: RawPattern | None = None
) -> SourceReader:
    """The reader of one session's recording: a legacy folder gets nominal intrinsics, a raw one its pattern."""
    if mapping.source.kind == "deepsoro":
        return DeepSoRoReader(path, options, intrinsics=nominal_intrinsics(path, mapping))
    if mapping.source.kind == "raw" and raw_pattern is not None:
        return RawCaptureReader(path, options, pattern=raw_pattern)
    return open_reader(path, mapping.source.kind, options)
