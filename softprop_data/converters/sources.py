"""Which reader reads a recording: its source kind from its content (never its name), and the reader of each kind."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from softprop_data.capture.mapping import CaptureMapping
from softprop_data.converters.base import ReaderOptions, SourceReader
from softprop_data.converters.deepsoro import DeepSoRoReader, is_deepsoro_folder, nominal_intrinsics
from softprop_data.converters.raw import RawCaptureReader, RawPattern
from softprop_data.converters.signatures import RecordingFormat, read_signature
from softprop_data.errors import ConversionError

__all__ = ["detect_kind", "open_reader", "open_session_reader"]


_SOURCE_KINDS: dict[RecordingFormat, str] = {
    "rosbag1": "rosbag1",
    "mcap": "rosbag2",
    "sqlite3": "rosbag2",
    "lcm": "lcm",
}
_ROS = {"rosbag1", "rosbag2"}
_FOLDER_ADVICE = (
    "give a recording file, a ROS 2 bag folder (metadata.yaml), a raw capture folder (capture.json), a legacy "
    "DeepSoRo folder (in/ and ex/), or a folder of images with --raw-pattern"
)


def detect_kind(path: Path) -> str:
    """The source kind of a recording, from its content: a file's first bytes, or the files that make a folder one.

    A bare ``.mcap`` or ``.db3`` file is a ``rosbag2`` source, as a bag folder is.
    """
    if path.is_dir():
        return _folder_kind(path)
    if not path.is_file():
        raise ConversionError(f"{path}: no such file or folder; check the path")
    signature = read_signature(path)
    if signature.format is None:
        raise signature.refusal(path)
    return _SOURCE_KINDS[signature.format]


def _folder_kind(path: Path) -> str:
    if (path / "metadata.yaml").is_file():
        return "rosbag2"
    if (path / "capture.json").is_file():
        return "raw"
    if is_deepsoro_folder(path):
        return "deepsoro"
    files = sorted(item for item in path.iterdir() if item.is_file())[:50]
    recordings = [item.name for item in files if read_signature(item).format is not None]
    if recordings:
        raise ConversionError(
            f"{path}: a folder without metadata.yaml holding the recording {', '.join(recordings[:3])}, not a "
            f"recording itself; give the file ({path / recordings[0]}), or restore the bag's metadata.yaml"
        )
    what = "an empty folder" if not any(path.iterdir()) else "a folder of no recording softprop-data knows"
    raise ConversionError(f"{path}: {what}; {_FOLDER_ADVICE}")


def _check_kind(path: Path, kind: str) -> None:
    """Refuse a recording file whose content is not of the kind the mapping says (ROS 1 and 2 share a reader)."""
    if kind not in (*_ROS, "lcm") or not path.is_file():
        return
    signature = read_signature(path)
    if signature.format is None:
        raise signature.refusal(path)
    found = _SOURCE_KINDS[signature.format]
    if found != kind and not {found, kind} <= _ROS:
        raise ConversionError(
            f"{path}: the mapping's source.kind is {kind}, but the file is {signature.looks_like} ({found}); "
            f"set source.kind = {found!r} in the mapping"
        )


def open_reader(
    path: Path, kind: str | None = None, options: ReaderOptions | None = None, *, type_paths: Sequence[Path] = ()
) -> SourceReader:
    """A reader for the recording at ``path`` (``kind`` as the mapping says, else detected).

    ``type_paths``: ``.lcm`` type files (or folders) an LCM log's own channels are decoded with.
    """
    if kind is None:
        kind = detect_kind(path)
    else:
        _check_kind(path, kind)
    if kind in _ROS:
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
