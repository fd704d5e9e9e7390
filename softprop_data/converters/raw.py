"""Raw capture folders (``schemas/raw-capture-1.0.md``), and ad-hoc image folders described by a pattern.

A raw capture session is ``capture.json`` plus ``streams/<stream>/index.csv`` and the files the
index names. Each stream is read row by row and the streams are merged in stamp order, so a
session is never held in memory. Without ``capture.json``, a ``RawPattern`` says which files
make which stream and where their stamps come from, for layouts such as Open3D's or TUM's
RGB-D folders (``color/00000.jpg``, ``depth/00000.png``, ``camera_primesense.json``).
"""

from __future__ import annotations

import csv
import heapq
import re
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path, PurePosixPath
from typing import Any, Literal, cast, get_args

import numpy as np

from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo
from softprop_data.converters.raw_files import BadFile, cloud_message, depth_message, read_camera_info, read_image
from softprop_data.errors import ConversionError
from softprop_data.records.messages import (
    CameraInfoMessage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamKind,
)
from softprop_data.textio import load_json, read_text

__all__ = ["PatternStream", "RawCaptureReader", "RawPattern"]

TimeFrom = Literal["name", "file", "index"]

RAW_FORMAT = "softprop-raw-capture"
_MM_PER_UNIT = {"m": 1000.0, "mm": 1.0}
_POSE_COLUMNS = [f"m{row}{column}" for row in range(4) for column in range(4)]
_COLUMNS: dict[str, list[str]] = {
    "depth": ["time_ns", "frame_id", "file", "depth_scale_mm"],
    "pose": ["time_ns", "parent_frame", "child_frame", *_POSE_COLUMNS],
}
_NUMBER = re.compile(r"\d+(?:\.\d+)?")
CAPTURE_LIMIT_BYTES = 4 * 2**20  # capture.json lists streams: a few kB
LISTING_LIMIT_BYTES = 256 * 2**20  # a timestamps listing has a line per file


@dataclass(frozen=True)
class PatternStream:
    """One stream of an ad-hoc folder: its files (a glob below the folder), what they hold, their stamps.

    ``time`` says where each file's stamp comes from:

    - ``"name"``: the last number in the file name, times ``unit_ns`` (TUM's ``1305031102.175304.png``
      with the default 1e9, seconds);
    - ``"file"``: the number before the file's path on its line of ``timestamps`` (TUM's ``rgb.txt``
      or ``associations.txt``), times ``unit_ns``; a line without one (Open3D's ``rgbd.match``)
      gives its line number / ``rate_hz``, so the files of one line share a stamp;
    - ``"index"``: the file's place in numeric file-name order / ``rate_hz``.

    Kinds: ``image`` / ``color`` (any image cv2 reads; ``.jpg`` kept as its bytes), ``depth`` (16-bit
    PNG, ``depth_scale_mm`` mm per unit), ``cloud`` (``.ply`` or ``.pcd``) and ``camera_info`` (a JSON
    file in the raw capture format or Open3D's ``PinholeCameraIntrinsic`` format).
    """

    name: str  # the stream (topic) name, e.g. "camera/color"
    kind: StreamKind
    glob: str  # e.g. "color/*.jpg"
    time: TimeFrom = "index"
    rate_hz: float = 30.0
    unit_ns: float = 1e9
    timestamps: str | None = None  # for time="file": the file, relative to the folder
    frame_id: str = ""  # default: the stream name's first part
    depth_scale_mm: float = 1.0


@dataclass(frozen=True)
class RawPattern:
    """The streams of an ad-hoc capture folder."""

    streams: tuple[PatternStream, ...]

    @classmethod
    def rgbd(
        cls,
        color: str = "color/*.jpg",
        depth: str = "depth/*.png",
        intrinsics: str | None = "camera_primesense.json",
        *,
        name: str = "camera",
        depth_scale_mm: float = 1.0,
        rate_hz: float = 30.0,
        time: TimeFrom = "index",
        timestamps: str | None = None,
    ) -> RawPattern:
        """One RGB-D camera, Open3D's test layout by default: ``<name>/color``, ``/depth`` and ``/camera_info``."""
        timing: dict[str, Any] = {"time": time, "rate_hz": rate_hz, "timestamps": timestamps, "frame_id": name}
        streams = [
            PatternStream(f"{name}/color", "color", color, **timing),
            PatternStream(f"{name}/depth", "depth", depth, depth_scale_mm=depth_scale_mm, **timing),
        ]
        if intrinsics is not None:
            streams.insert(0, PatternStream(f"{name}/camera_info", "camera_info", intrinsics, frame_id=name))
        return cls(tuple(streams))

    @classmethod
    def preset(cls, name: str) -> RawPattern:
        """A pattern by its ``--raw-pattern`` name: ``rgbd`` (:meth:`rgbd`) or ``rgbd-tiff`` (TIFF depth)."""
        if name == "rgbd":
            return cls.rgbd()
        if name == "rgbd-tiff":
            return cls.rgbd(depth="depth/*.tif")
        raise ConversionError(f"raw pattern {name!r} is not one softprop-data knows; use rgbd or rgbd-tiff")


@dataclass(frozen=True)
class _Stream:
    name: str
    kind: StreamKind
    folder: Path


class RawCaptureReader(SourceReader):
    """One raw capture session folder, or, with ``pattern``, an ad-hoc folder of image files."""

    kind = "raw"

    def __init__(self, path: Path, options: ReaderOptions | None = None, *, pattern: RawPattern | None = None) -> None:
        super().__init__(path, options)
        for stream in pattern.streams if pattern is not None else ():
            if stream.kind == "pose":
                raise ConversionError(
                    f"{self.path}: pattern stream {stream.name!r} is a pose stream; patterns read image, color, "
                    "depth, cloud and camera_info files, so write poses as a raw capture pose index.csv"
                )
        self.pattern = pattern
        self._scale = _MM_PER_UNIT[self.options.length_unit]
        self._streams: list[_Stream] | None = None

    # -- the documented layout -------------------------------------------------------------

    def _layout(self) -> list[_Stream]:
        if self._streams is None:
            self._streams = _read_capture(self.path / "capture.json")
        return self._streams

    def _names(self) -> list[str]:
        if self.pattern is not None:
            return [stream.name for stream in self.pattern.streams]
        return [stream.name for stream in self._layout()]

    def topics(self) -> list[TopicInfo]:
        """Every stream with its kind as type (as the mapping's ``[streams]`` say it), count and span."""
        if self.pattern is not None:
            return [self._pattern_topic(stream) for stream in self.pattern.streams]
        return [self._index_topic(stream) for stream in self._layout()]

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        """The messages of streams ``topics``, merged across streams in stamp order."""
        self.check_known(topics, self._names(), noun="stream", where="the raw capture", none="no streams")
        if self.pattern is not None:
            sources = [self._pattern_messages(stream) for stream in self.pattern.streams if stream.name in topics]
        else:
            sources = [self._index_messages(stream) for stream in self._layout() if stream.name in topics]
        return heapq.merge(*sources, key=lambda message: message.time_ns)

    def _rows(self, stream: _Stream) -> Iterator[tuple[str, dict[str, str]]]:
        """(where, row) of the stream's index.csv, streaming; ``where`` names the file, row and stream."""
        index = stream.folder / "index.csv"
        columns = _COLUMNS.get(stream.kind, ["time_ns", "frame_id", "file"])
        if index.exists() and not index.is_file():
            raise ConversionError(f"{index}: the index of stream {stream.name!r} is not a regular file; give a file")
        try:
            handle = index.open(newline="", encoding="utf-8")
        except OSError as error:
            raise ConversionError(
                f"{index}: cannot read the index of stream {stream.name!r} ({error.strerror}); "
                "every stream in capture.json needs its folder with index.csv"
            ) from error
        with handle:
            try:
                reader = csv.DictReader(handle)
                absent = [column for column in columns if column not in (reader.fieldnames or [])]
                if absent:
                    raise ConversionError(
                        f"{index}: stream {stream.name!r} lacks the column(s) {', '.join(absent)}; a {stream.kind} "
                        f"index has {','.join(columns)} (schemas/raw-capture-1.0.md)"
                    )
                for line, row in enumerate(reader, start=2):
                    yield f"{index}, line {line} (stream {stream.name!r})", row
            except (UnicodeDecodeError, csv.Error) as error:
                raise ConversionError(
                    f"{index}: the index of stream {stream.name!r} is not UTF-8 CSV ({error}); fix or rewrite it"
                ) from None

    def _index_topic(self, stream: _Stream) -> TopicInfo:
        stamps = [_integer(row.get("time_ns"), where, "time_ns") for where, row in self._rows(stream)]
        return TopicInfo(stream.name, stream.kind, len(stamps), min(stamps, default=None), max(stamps, default=None))

    def _index_messages(self, stream: _Stream) -> Iterator[Message]:
        for where, row in self._rows(stream):
            time_ns = None
            try:
                time_ns = _integer(row.get("time_ns"), where, "time_ns")
                message = self._index_message(stream, row, time_ns, where)
            except BadFile as error:
                self._bad(stream.name, time_ns, str(error), stream.folder / (row.get("file") or ""))
                continue
            yield message

    def _index_message(self, stream: _Stream, row: dict[str, str], time_ns: int, where: str) -> Message:
        if stream.kind == "pose":
            values = [_number(row.get(column), where, column) for column in _POSE_COLUMNS]
            matrix = np.array(values, dtype=np.float64).reshape(4, 4)
            matrix[:3, 3] *= self._scale
            parent, child = row.get("parent_frame") or "", row.get("child_frame") or ""
            return PoseMessage(stream.name, time_ns, parent, child, matrix)
        name = row.get("file") or ""
        if not name or PurePosixPath(name).name != name:
            raise BadFile(f"{where}: file {name!r} is not a file name in the stream's folder; fix index.csv")
        path = stream.folder / name
        scale_mm = _number(row.get("depth_scale_mm"), where, "depth_scale_mm") if stream.kind == "depth" else 1.0
        return self._load(stream.name, stream.kind, path, time_ns, row.get("frame_id") or "", scale_mm)

    def _load(self, stream: str, kind: StreamKind, path: Path, time_ns: int, frame_id: str, scale: float) -> Message:
        if kind in ("image", "color"):
            return ImageMessage(stream, time_ns, frame_id, read_image(path, stream))
        if kind == "depth":
            return depth_message(stream, time_ns, frame_id, path, scale)
        if kind == "camera_info":
            return CameraInfoMessage(stream, time_ns, frame_id, read_camera_info(path, stream))
        if kind == "cloud":
            return cloud_message(stream, time_ns, frame_id, path, self._scale)
        raise ConversionError(f"{path}: stream {stream!r} of kind {kind!r} has no file format; fix the stream kind")

    def _bad(self, stream: str, time_ns: int | None, reason: str, source: Path) -> None:
        if self.options.on_error == "fail":
            raise ConversionError(reason)
        if self.options.report is not None:
            self.options.report(BadMessage(str(source), stream, time_ns, reason))

    # -- patterns --------------------------------------------------------------------------

    def _pattern_files(self, stream: PatternStream) -> list[tuple[int, Path]]:
        """(stamp, file) of every file of the stream, in stamp order."""
        files = sorted((path for path in self.path.glob(stream.glob) if path.is_file()), key=_natural)
        if not files:
            raise ConversionError(
                f"{self.path}: no file matches {stream.glob!r} (stream {stream.name!r}); fix the pattern's glob"
            )
        if stream.time == "name":
            stamped = [(_name_stamp(path, stream), path) for path in files]
        elif stream.time == "file":
            stamped = self._listed_stamps(stream, files)
        else:
            stamped = [(_period_stamp(number, stream), path) for number, path in enumerate(files)]
        return sorted(stamped, key=lambda item: (item[0], _natural(item[1])))

    def _listed_stamps(self, stream: PatternStream, files: list[Path]) -> list[tuple[int, Path]]:
        if stream.timestamps is None:
            raise ConversionError(f"stream {stream.name!r}: time='file' needs timestamps=<file>; set it in the pattern")
        listing = self.path / stream.timestamps
        wanted = {path.relative_to(self.path).as_posix(): path for path in files}
        stamps: dict[str, int] = {}
        what = f"timestamps of stream {stream.name!r}"
        text = read_text(listing, what=what, limit=LISTING_LIMIT_BYTES, error=ConversionError)
        lines = [line.split() for line in text.splitlines()]
        entries = [words for words in lines if words and not words[0].startswith("#")]
        for number, words in enumerate(entries):
            for place, word in enumerate(words):
                if word in wanted and word not in stamps:
                    before = words[place - 1] if place else ""
                    stamp = _decimal_ns(before, stream.unit_ns) if _NUMBER.fullmatch(before) else None
                    stamps[word] = stamp if stamp is not None else _period_stamp(number, stream)
        unlisted = [name for name in wanted if name not in stamps]
        if unlisted:
            raise ConversionError(
                f"{listing}: {len(unlisted)} file(s) of stream {stream.name!r} are not listed, first {unlisted[0]}; "
                "list them or narrow the pattern's glob"
            )
        return [(stamps[name], path) for name, path in wanted.items()]

    def _pattern_topic(self, stream: PatternStream) -> TopicInfo:
        stamped = self._pattern_files(stream)
        return TopicInfo(stream.name, stream.kind, len(stamped), stamped[0][0], stamped[-1][0])

    def _pattern_messages(self, stream: PatternStream) -> Iterator[Message]:
        frame_id = stream.frame_id or stream.name.split("/")[0]
        for time_ns, path in self._pattern_files(stream):
            try:
                message = self._load(stream.name, stream.kind, path, time_ns, frame_id, stream.depth_scale_mm)
            except BadFile as error:
                self._bad(stream.name, time_ns, str(error), path)
                continue
            yield message


# ----------------------------------------------------------------------------------------------- capture.json


def _read_capture(path: Path) -> list[_Stream]:
    if not path.exists():
        raise ConversionError(
            f"{path}: no capture.json; a raw capture session folder needs one "
            "(schemas/raw-capture-1.0.md); for another layout pass --raw-pattern (a RawPattern in Python)"
        )
    description = load_json(path, what="capture.json", limit=CAPTURE_LIMIT_BYTES, error=ConversionError)
    if not isinstance(description, dict) or description.get("format") != RAW_FORMAT:
        raise ConversionError(f"{path}: 'format' is not {RAW_FORMAT!r}; this is not a softprop raw capture")
    version = str(description.get("version", ""))
    if not re.fullmatch(r"1\.\d+\.\d+", version):
        raise ConversionError(f"{path}: raw capture version {version!r} is not 1.x.y; this softprop-data reads 1.x")
    streams = description.get("streams")
    if not isinstance(streams, list):
        raise ConversionError(f"{path}: 'streams' must be an array of stream objects; fix capture.json")
    return [_capture_stream(path, number, entry) for number, entry in enumerate(streams)]


def _capture_stream(path: Path, number: int, entry: Any) -> _Stream:
    where = f"{path}: streams[{number}]"
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise ConversionError(f"{where} must be an object with a 'name'; fix capture.json")
    name = entry["name"]
    kind = entry.get("kind")
    if kind not in get_args(StreamKind):
        raise ConversionError(f"{where} ({name!r}): kind {kind!r} is not one of {', '.join(get_args(StreamKind))}")
    folder = PurePosixPath(str(entry.get("folder", f"streams/{name}")))
    if folder.is_absolute() or ".." in folder.parts:
        raise ConversionError(f"{where} ({name!r}): folder {str(folder)!r} must stay inside the session folder")
    linked = (path.parent / folder).resolve()
    if not linked.is_relative_to(path.parent.resolve()):
        raise ConversionError(
            f"{where} ({name!r}): folder {str(folder)!r} links to {linked}; it must stay inside the session folder"
        )
    return _Stream(name, cast(StreamKind, kind), path.parent / folder)


# ----------------------------------------------------------------------------------------------- values


def _integer(text: str | None, where: str, column: str) -> int:
    try:
        return int(text or "")
    except ValueError:
        raise BadFile(f"{where}: {column} {text!r} is not an integer; fix index.csv") from None


def _number(text: str | None, where: str, column: str) -> float:
    try:
        return float(text or "")
    except ValueError:
        raise BadFile(f"{where}: {column} {text!r} is not a number; fix index.csv") from None


def _natural(path: Path) -> list[Any]:
    """A sort key that puts ``frame10`` after ``frame9``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.as_posix())]


def _decimal_ns(text: str, unit_ns: float) -> int:
    try:
        value = Decimal(text) * Decimal(repr(float(unit_ns)))
    except InvalidOperation:
        raise ConversionError(f"{text!r} is not a number of time units") from None
    return int(value.to_integral_value(ROUND_HALF_EVEN))


def _name_stamp(path: Path, stream: PatternStream) -> int:
    numbers = _NUMBER.findall(path.name.removesuffix(path.suffix))
    if not numbers:
        raise ConversionError(
            f"{path}: stream {stream.name!r} takes stamps from file names, but this name has no number; "
            "use time='index' or 'file'"
        )
    return _decimal_ns(numbers[-1], stream.unit_ns)


def _period_stamp(number: int, stream: PatternStream) -> int:
    if stream.rate_hz <= 0:
        raise ConversionError(f"stream {stream.name!r}: rate_hz must be positive to stamp files by their order")
    return round(number * 1e9 / stream.rate_hz)
