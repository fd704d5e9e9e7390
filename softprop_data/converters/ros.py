"""ROS 1 bags and ROS 2 bag folders (sqlite3 or mcap storage), read through ``rosbags`` without a ROS install.

Message types come from the definitions the bag carries (every ROS 1 bag, and ROS 2 bags written
by Iron or newer, or by rosbags); where the bag has none, from the standard ROS 1 Noetic or ROS 2
Humble types. What each supported type becomes:

- ``sensor_msgs/msg/Image``: rgb8, bgr8, mono8, rgba8 and bgra8 become an RGB ``ImageMessage``;
  16UC1 a uint16 ``DepthMessage`` in mm (REP 118), 32FC1 a float32 one in metres (non-finite -> 0).
- ``sensor_msgs/msg/CompressedImage``: JPEG or PNG, kept as its bytes in an ``EncodedImage``.
- ``sensor_msgs/msg/CameraInfo``: a ``CameraInfoMessage``.
- ``sensor_msgs/msg/PointCloud2``: a ``CloudMessage`` of the finite points (the others counted in
  ``non_finite``; a cloud with none is a bad message), with packed ``rgb`` / ``rgba`` or separate
  ``r g b`` colours where present.
- ``geometry_msgs/msg/PoseStamped`` (child frame = the topic), ``geometry_msgs/msg/TransformStamped``
  and ``tf2_msgs/msg/TFMessage`` (one record per transform): ``PoseMessage``.

Lengths (translations and points) are in ``options.length_unit`` in the bag (``m`` for ROS) and
come out in mm. A record's time is its ``header.stamp`` (a TFMessage's: each transform's);
messages without a header, and headers whose stamp was left at zero, take the bag time. ``topics()``
reports the same stamps, read from the serialized bytes in one pass over the bag without decoding.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Collection, Iterable, Iterator
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from softprop_data.capture.transforms import matrix_from_quaternion
from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo
from softprop_data.converters.signatures import RecordingFormat, RosbagsPath, read_signature, rosbags_alias
from softprop_data.errors import ConversionError
from softprop_data.format.imagecodec import MAX_PIXELS, declared_size
from softprop_data.records.messages import (
    CameraInfo,
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
)
from softprop_data.textio import read_text

__all__ = ["RosbagReader"]

_TF_MESSAGE_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_IMAGE_LAYOUTS = {  # encoding -> (channels, numpy type code)
    "rgb8": (3, "u1"),
    "bgr8": (3, "u1"),
    "mono8": (1, "u1"),
    "rgba8": (4, "u1"),
    "bgra8": (4, "u1"),
    "16uc1": (1, "u2"),
    "32fc1": (1, "f4"),
}
_METADATA_BYTES = 16 * 2**20  # a ROS 2 bag's metadata.yaml lists its topics and files: a few kB
_SAID_CHARACTERS = 300  # of a back end's complaint, folded onto the one line of the error
_POINT_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}  # PointField.datatype


@cache
def _ros1_store() -> Typestore:
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(_TF_MESSAGE_ROS1, "tf2_msgs/msg/TFMessage"))  # Noetic's store lacks it
    return store


@cache
def _ros2_store() -> Typestore:
    return get_typestore(Stores.ROS2_HUMBLE)


@dataclass(frozen=True)
class _Where:
    """A message being decoded: where it is (for error messages) and the length scale to mm."""

    path: Path
    topic: str
    time_ns: int
    scale: float

    @property
    def on(self) -> str:
        return f"on topic {self.topic} at stamp {self.time_ns}"

    def error(self, message: str) -> ConversionError:
        return ConversionError(f"{self.path}: {message}")


class RosbagReader(SourceReader):
    """A ROS 1 ``.bag`` file (uncompressed, bz2 or lz4 chunks) or a ROS 2 bag folder (sqlite3 or mcap)."""

    def __init__(self, path: Path, options: ReaderOptions | None = None) -> None:
        super().__init__(path, options)
        self.kind, self._format = _recording(self.path)
        self._reader: AnyReader | None = None
        self._alias: RosbagsPath | None = None  # a bag file of another name, linked under its suffix for rosbags
        self._scale = 1000.0 if self.options.length_unit == "m" else 1.0

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()
        alias, self._alias = self._alias, None
        if alias is not None:
            alias.cleanup()

    def topics(self) -> list[TopicInfo]:
        """Every (topic, type) with its count and header-stamp span (bag time where there is no header).

        Reads the whole bag once, but only the stamps of each message, not the full message.
        """
        reader = self._open()
        spans: dict[tuple[str, str], list[int]] = {(c.topic, c.msgtype): [] for c in reader.connections}
        skips = {msgtype: self._stamp_skip(msgtype) for _, msgtype in spans}
        for connection, bag_ns, raw in self._raw(reader.connections):
            skip = skips[connection.msgtype]
            stamp = None if skip is None else _raw_stamp(raw, self.kind, skip)
            spans[(connection.topic, connection.msgtype)].append(stamp or bag_ns)
        return [
            TopicInfo(topic, msgtype, len(stamps), min(stamps, default=None), max(stamps, default=None))
            for (topic, msgtype), stamps in spans.items()
        ]

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        connections = self._requested(topics)
        if not connections:
            return
        for connection, bag_ns, raw in self._raw(connections):
            yield from self._decode(connection, bag_ns, raw)

    # ------------------------------------------------------------------------------------ reading

    def _open(self) -> AnyReader:
        if self._reader is None:
            if self.path.is_dir():  # rosbags reads metadata.yaml whole, so a FIFO or a huge file is refused first
                read_text(
                    self.path / "metadata.yaml", what="bag metadata", limit=_METADATA_BYTES, error=ConversionError
                )
            fallback = _ros2_store() if self.kind == "rosbag2" else _ros1_store()
            if self._format is not None and self._alias is None:
                self._alias = rosbags_alias(self.path, self._format)
            try:
                reader = AnyReader([self._alias.path if self._alias else self.path], default_typestore=fallback)
                reader.open()
            except Exception as error:  # rosbags and its storage back ends raise assorted errors on damage
                raise self._damaged(error) from error
            self._reader = reader
        return self._reader

    def _raw(self, connections: Iterable[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        iterator = self._open().messages(connections=list(connections))
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                return
            except Exception as error:  # as in _open: lz4, bz2, sqlite and mcap errors all mean damage
                raise self._damaged(error) from error
            yield item

    def _damaged(self, error: Exception) -> ConversionError:
        said = " ".join("".join(letter if letter.isprintable() else " " for letter in str(error)).split())
        return ConversionError(
            f"{self.path}: the bag is truncated or damaged ({type(error).__name__}: {said[:_SAID_CHARACTERS]}); "
            "copy it again from the recorder, or repair it (ROS 1: rosbag reindex; ROS 2: ros2 bag reindex)"
        )

    def _requested(self, topics: Collection[str]) -> list[Connection]:
        connections = self._open().connections
        present = {connection.topic for connection in connections}
        if missing := sorted(set(topics) - present):
            raise ConversionError(
                f"{self.path}: topic {', '.join(missing)} is not in the bag (it has {', '.join(sorted(present))}); "
                "fix the topic names in the mapping"
            )
        chosen = [connection for connection in connections if connection.topic in topics]
        for connection in chosen:
            if connection.msgtype not in _DECODERS:
                raise ConversionError(
                    f"{self.path}: topic {connection.topic} carries {connection.msgtype}, which softprop-data does "
                    f"not convert; map only topics of {', '.join(sorted(_DECODERS))}"
                )
        return chosen

    def _store(self, msgtype: str) -> Typestore:
        reader = self._open()
        if msgtype in reader.typestore.fielddefs:
            return reader.typestore
        return _ros2_store() if self.kind == "rosbag2" else _ros1_store()

    def _stamp_skip(self, msgtype: str) -> int | None:
        """Where _raw_stamp finds the stamp of ``msgtype``: 0 for a leading header, None for no stamp."""
        if msgtype == "tf2_msgs/msg/TFMessage":
            return 4
        definition: Any = self._store(msgtype).fielddefs.get(msgtype)
        first = definition[1][0] if definition and definition[1] else None
        return 0 if first is not None and first[0] == "header" and first[1][1] == "std_msgs/msg/Header" else None

    def _decode(self, connection: Connection, bag_ns: int, raw: bytes) -> list[Message]:
        where = _Where(self.path, connection.topic, bag_ns, self._scale)
        try:
            message = self._deserialize(where, connection.msgtype, raw)
            if hasattr(message, "header"):
                where = replace(where, time_ns=_stamp(message.header, bag_ns))
            return _DECODERS[connection.msgtype](where, message)
        except ConversionError as error:
            if self.options.on_error != "skip":
                raise
            if self.options.report is not None:
                self.options.report(BadMessage(str(self.path), connection.topic, where.time_ns, str(error)))
            return []

    def _deserialize(self, where: _Where, msgtype: str, raw: bytes) -> Any:
        store = self._store(msgtype)
        try:
            return (
                store.deserialize_cdr(raw, msgtype) if self.kind == "rosbag2" else store.deserialize_ros1(raw, msgtype)
            )
        except SerdeError as error:
            raise where.error(
                f"{msgtype} {where.on} (bag time) does not deserialize ({error}); the message is damaged, "
                "re-record it or skip bad messages"
            ) from error


def _recording(path: Path) -> tuple[str, RecordingFormat | None]:
    """rosbag1 or rosbag2, by content, and the format of a bag file (None for a ROS 2 bag folder)."""
    give = "give the .bag file (ROS 1), or the bag folder holding metadata.yaml or its .mcap or .db3 file (ROS 2)"
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise ConversionError(f"{path}: a folder without metadata.yaml, so not a ROS 2 bag; {give}")
        return "rosbag2", None
    if not path.exists():
        raise ConversionError(f"{path}: does not exist; {give}")
    signature = read_signature(path)
    if signature.format not in ("rosbag1", "mcap", "sqlite3"):
        raise ConversionError(
            f"{path}: is neither a ROS 1 .bag file nor a ROS 2 bag folder, but {signature.looks_like}; {give}"
        )
    return ("rosbag1" if signature.format == "rosbag1" else "rosbag2"), signature.format


def _stamp(header: Any, bag_ns: int) -> int:
    """header.stamp in ns; a stamp left at zero means the publisher never set it, so the bag time stands in."""
    stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return stamp or bag_ns


def _raw_stamp(raw: bytes, kind: str, skip: int) -> int | None:
    """The first header.stamp, read straight from the serialized bytes ``skip`` bytes in.

    ROS 1 puts it after the header's seq, CDR after its 4-byte encapsulation: both at 4 + skip.
    ``skip`` is 4 for a TFMessage, past the transform count (the stamp is its first transform's).
    """
    start = 4 + skip
    if len(raw) < start + 8:
        return None
    order = "<" if kind == "rosbag1" or raw[1] & 1 else ">"
    if skip and struct.unpack_from(f"{order}I", raw, start - 4)[0] == 0:
        return None
    sec, nanosec = struct.unpack_from(f"{order}II", raw, start)
    return int(sec) * 1_000_000_000 + int(nanosec)


# ------------------------------------------------------------------------------------------ images


def _pixels(where: _Where, message: Any) -> tuple[str, npt.NDArray[Any]]:
    """The encoding (lower case) and the (H, W, C) pixels, honouring ``step`` padding and byte order."""
    encoding = str(message.encoding).lower()
    if encoding not in _IMAGE_LAYOUTS:
        raise where.error(f"unsupported encoding {message.encoding} {where.on}; convert to rgb8/bgr8/mono8/16UC1/32FC1")
    channels, code = _IMAGE_LAYOUTS[encoding]
    dtype = np.dtype(code).newbyteorder(">" if message.is_bigendian else "<")
    height, width, step = int(message.height), int(message.width), int(message.step)
    data = np.ascontiguousarray(message.data, dtype=np.uint8)
    row = width * channels * dtype.itemsize
    if step < row or data.size < (step * (height - 1) + row if height else 0):
        raise where.error(
            f"Image {where.on} holds {data.size} bytes with step {step}, too few for {width}x{height} "
            f"{message.encoding}; the message is damaged: re-record it or skip bad messages"
        )
    strides = (step, channels * dtype.itemsize, dtype.itemsize)
    pixels = np.ndarray((height, width, channels), dtype=dtype, buffer=data, strides=strides)
    return encoding, pixels.astype(dtype.newbyteorder("="))


def _image(where: _Where, message: Any) -> list[Message]:
    encoding, pixels = _pixels(where, message)
    frame = str(message.header.frame_id)
    if encoding == "16uc1":
        return [DepthMessage(where.topic, where.time_ns, frame, pixels[..., 0].astype(np.uint16), 1.0)]
    if encoding == "32fc1":
        depth = pixels[..., 0].astype(np.float32)
        depth[~np.isfinite(depth)] = 0.0  # NaN and +-inf mean no return (REP 117)
        return [DepthMessage(where.topic, where.time_ns, frame, depth, 1000.0)]
    rgb = {
        "rgb8": pixels,
        "bgr8": pixels[..., ::-1],
        "mono8": np.repeat(pixels, 3, axis=2),
        "rgba8": pixels[..., :3],
        "bgra8": pixels[..., 2::-1],
    }[encoding]
    return [ImageMessage(where.topic, where.time_ns, frame, np.ascontiguousarray(rgb, dtype=np.uint8))]


def _compressed(where: _Where, message: Any) -> list[Message]:
    data = np.ascontiguousarray(message.data, dtype=np.uint8).tobytes()
    named = str(message.format).lower()
    if "compresseddepth" in named:
        raise where.error(
            f"unsupported CompressedImage format {message.format!r} {where.on}; republish depth as a 16UC1 Image"
        )
    sniffed = "png" if data.startswith(_PNG_MAGIC) else "jpeg" if data.startswith(_JPEG_MAGIC) else None
    declared = "png" if "png" in named else "jpeg" if "jpeg" in named or "jpg" in named else None
    encoding = sniffed or declared
    if encoding is None:
        raise where.error(f"unsupported CompressedImage format {message.format!r} {where.on}; use jpeg or png")
    size = declared_size(data)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise where.error(f"{encoding.upper()} {where.on} declares {size[0]}x{size[1]} pixels; re-record it")
    if sniffed is None or cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) is None:
        raise where.error(
            f"corrupt {encoding.upper()} {where.on}: the image data does not decode; re-record it or skip bad messages"
        )
    image = EncodedImage(data, "png" if encoding == "png" else "jpeg")
    return [ImageMessage(where.topic, where.time_ns, str(message.header.frame_id), image)]


def _camera_info(where: _Where, message: Any) -> list[Message]:
    intrinsics = np.asarray(_field(message, "k"), dtype=np.float64)
    distortion = np.asarray(_field(message, "d"), dtype=np.float64).reshape(-1)
    if intrinsics.size != 9:
        raise where.error(f"CameraInfo {where.on} has {intrinsics.size} values in K, not 9; fix the publisher")
    model = str(message.distortion_model)
    if distortion.size == 0:  # an uncalibrated driver leaves D empty: no distortion
        distortion, model = np.zeros(5), model or "plumb_bob"
    info = CameraInfo(int(message.width), int(message.height), intrinsics.reshape(3, 3), distortion, model)
    return [CameraInfoMessage(where.topic, where.time_ns, str(message.header.frame_id), info)]


def _field(message: Any, name: str) -> Any:
    """A CameraInfo matrix: ROS 2 spells it ``k``, ROS 1 ``K``."""
    return getattr(message, name) if hasattr(message, name) else getattr(message, name.upper())


# ------------------------------------------------------------------------------------------ clouds


def _cloud(where: _Where, message: Any) -> list[Message]:
    fields = {str(field.name): field for field in message.fields}
    if not {"x", "y", "z"} <= fields.keys():
        raise where.error(
            f"PointCloud2 {where.on} has no xyz fields (fields: {', '.join(fields) or 'none'}); "
            "publish x, y and z, or leave the topic out of the mapping"
        )
    rows = _point_rows(where, message)
    big = bool(message.is_bigendian)
    xyz = np.stack([_column(where, rows, fields[axis], big) for axis in "xyz"], axis=1)
    finite = np.all(np.isfinite(xyz), axis=1)
    dropped = int(len(finite) - np.count_nonzero(finite))
    if dropped == len(finite):
        raise where.error(f"PointCloud2 {where.on} has no finite point ({dropped} non-finite); pass --on-error skip")
    colors = _colors(where, rows, fields, big)
    points = (xyz[finite] * where.scale).astype(np.float32)
    frame = str(message.header.frame_id)
    return [
        CloudMessage(where.topic, where.time_ns, frame, points, None if colors is None else colors[finite], dropped)
    ]


def _point_rows(where: _Where, message: Any) -> npt.NDArray[np.uint8]:
    """The points as (N, point_step) bytes, rows of an organised cloud unpadded."""
    height, width, point_step = int(message.height), int(message.width), int(message.point_step)
    row_step = int(message.row_step) if height > 1 else width * point_step
    data = np.ascontiguousarray(message.data, dtype=np.uint8)
    needed = row_step * (height - 1) + width * point_step if height and width else 0
    if point_step <= 0 or row_step < width * point_step or data.size < needed:
        raise where.error(
            f"PointCloud2 {where.on} holds {data.size} bytes, too few for {width}x{height} points of "
            f"{point_step} bytes (row_step {message.row_step}); the message is damaged: re-record it or skip bad "
            "messages"
        )
    shape, strides = (height, width, point_step), (row_step, point_step, 1)
    rows: npt.NDArray[np.uint8] = np.ndarray(shape, dtype=np.uint8, buffer=data, strides=strides)
    return rows.reshape(-1, point_step)


def _column(
    where: _Where, rows: npt.NDArray[np.uint8], field: Any, big: bool, code: str | None = None
) -> npt.NDArray[Any]:
    """One field of every point as float64, or its bytes as ``code`` (for packed colours)."""
    datatype = _POINT_TYPES.get(int(field.datatype))
    if datatype is None:
        raise where.error(f"PointCloud2 {where.on}: field {field.name} has unknown datatype {field.datatype}")
    dtype = np.dtype(code or datatype).newbyteorder(">" if big else "<")
    offset, step = int(field.offset), rows.shape[1]
    if offset + dtype.itemsize > step:
        raise where.error(
            f"PointCloud2 {where.on}: field {field.name} at offset {offset} runs past point_step {step}; "
            "fix the publisher"
        )
    values: npt.NDArray[Any] = np.ascontiguousarray(rows[:, offset : offset + dtype.itemsize]).view(dtype)[:, 0]
    return values.astype(np.dtype(code).newbyteorder("=") if code else np.float64)


def _colors(
    where: _Where, rows: npt.NDArray[np.uint8], fields: dict[str, Any], big: bool
) -> npt.NDArray[np.uint8] | None:
    packed = fields.get("rgb") or fields.get("rgba")
    if packed is not None:  # PCL packs 0x00RRGGBB into a float32
        value = _column(where, rows, packed, big, "u4")
        packed_rgb: npt.NDArray[np.uint8] = np.stack([value >> 16, value >> 8, value], axis=1).astype(np.uint8)
        return packed_rgb
    if {"r", "g", "b"} <= fields.keys():
        channels = [_column(where, rows, fields[name], big) for name in "rgb"]
        separate: npt.NDArray[np.uint8] = np.clip(np.stack(channels, axis=1), 0, 255).astype(np.uint8)
        return separate
    return None


# ------------------------------------------------------------------------------------------- poses


def _matrix(where: _Where, rotation: Any, translation: Any) -> npt.NDArray[np.float64]:
    quaternion = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    offset = np.array([translation.x, translation.y, translation.z], dtype=np.float64) * where.scale
    norm = float(np.linalg.norm(quaternion))
    if not (np.isfinite(norm) and norm > 1e-9 and np.all(np.isfinite(offset))):
        raise where.error(f"pose {where.on} has a zero or non-finite quaternion or translation; fix the publisher")
    return matrix_from_quaternion(quaternion, offset)


def _pose_stamped(where: _Where, message: Any) -> list[Message]:
    matrix = _matrix(where, message.pose.orientation, message.pose.position)
    return [PoseMessage(where.topic, where.time_ns, str(message.header.frame_id), where.topic, matrix)]


def _transform_stamped(where: _Where, message: Any) -> list[Message]:
    matrix = _matrix(where, message.transform.rotation, message.transform.translation)
    parent, child = str(message.header.frame_id), str(message.child_frame_id)
    return [PoseMessage(where.topic, where.time_ns, parent, child, matrix)]


def _tf(where: _Where, message: Any) -> list[Message]:
    records: list[Message] = []
    for transform in message.transforms:
        records += _transform_stamped(replace(where, time_ns=_stamp(transform.header, where.time_ns)), transform)
    return records


_DECODERS: dict[str, Callable[[_Where, Any], list[Message]]] = {
    "sensor_msgs/msg/Image": _image,
    "sensor_msgs/msg/CompressedImage": _compressed,
    "sensor_msgs/msg/CameraInfo": _camera_info,
    "sensor_msgs/msg/PointCloud2": _cloud,
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/TransformStamped": _transform_stamped,
    "tf2_msgs/msg/TFMessage": _tf,
}
