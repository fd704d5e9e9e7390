"""The mapping file: how the topics of a recording become a softprop dataset.

A recording (ROS bags, LCM logs, raw capture folders) carries images, depth, calibration and
transforms, but not what they mean: which topic is which internal camera, where each camera
sits in the body, which view a depth topic belongs to, what body was recorded. ``mapping.toml``
beside the recordings says it. ``schemas/mapping-1.0.md`` specifies it and
``schemas/mapping-1.0.json`` is its JSON Schema. Matrices are 4x4, ``T_a_b`` maps points of frame
``b`` into frame ``a``, translations in millimetres, whatever unit the recording uses.
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal, cast, get_args

import numpy as np
import numpy.typing as npt
import tomli_w

from softprop_data.errors import SchemaError, VersionError
from softprop_data.records.messages import StreamKind

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "MAPPING_VERSION",
    "BodyMapping",
    "BodyPoseMapping",
    "CameraMapping",
    "CaptureMapping",
    "ProcessingMapping",
    "RegistrationMapping",
    "SessionMapping",
    "SourceMapping",
    "StreamMapping",
    "SyncMapping",
    "TagMapping",
    "ViewMapping",
    "default_sync",
    "mapping_text",
    "read_mapping",
    "write_mapping",
]

MAPPING_VERSION = "1.0.0"
"""The version of the mapping format this module writes; it reads every 1.0.x."""

SourceKind = Literal["rosbag1", "rosbag2", "lcm", "raw", "deepsoro"]
Storage = Literal["sqlite3", "mcap"]
LengthUnit = Literal["mm", "m"]
Deformation = Literal["free", "compliant"]
PoseSourceKind = Literal["static", "tag"]
Matrix = npt.NDArray[np.float64]

DEFAULT_TOLERANCE_MS = 20.0
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class SourceMapping:
    """What the recordings are: their kind (and rosbag2 storage), the unit of their lengths, their origin."""

    kind: SourceKind
    sha256: str  # of what the recordings were made from (for the simulator, its configuration)
    storage: Storage | None = None  # rosbag2 only
    length_unit: LengthUnit = "mm"  # translations of pose/transform messages and cloud points in the recording
    generator: str = ""
    rig_metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraMapping:
    """An internal camera: the topics of its images and calibration, and T_body_camera (mm)."""

    name: str
    image: str
    camera_info: str
    T_body_camera: Matrix
    frame_id: str = ""


@dataclass(frozen=True)
class RegistrationMapping:
    """How an external view's extrinsics were found (``icp``, ``calibration``, ``simulator``, ...)."""

    method: str
    fitness: float | None = None
    rmse_mm: float | None = None


@dataclass(frozen=True)
class ProcessingMapping:
    """How a view's depth becomes a clean ground-truth cloud: crops, chroma key, outliers, size.

    Absent from a view, its depth is back-projected as it is: every valid pixel becomes a point.
    """

    range_mm: tuple[float, float] | None = None  # keep camera depths in [min, max]
    box_mm: Matrix | None = None  # (2, 3) min and max corners of a box in the body frame
    chroma_key: bool = True  # drop pixels whose registered colour is the curtain or a glove
    background_hsv: Matrix | None = None  # (2, 3) OpenCV HSV low and high of the curtain (default: green)
    glove_hsv: tuple[Matrix, ...] = ()  # (2, 3) HSV ranges of gloves; empty: the cleaning default
    outlier_neighbours: int = 20  # statistical outlier removal; 0 turns it off
    outlier_std_ratio: float = 2.0
    max_points: int = 4096  # every frame's cloud is down-sampled to at most this many points
    downsample: Literal["random", "voxel"] = "random"
    seed: int = 0


@dataclass(frozen=True)
class ViewMapping:
    """An external depth camera: its depth, colour, calibration (and cloud) topics, scale and T_world_view (mm)."""

    name: str
    depth: str
    camera_info: str
    T_world_view: Matrix
    registration: RegistrationMapping
    depth_scale_mm: float = 1.0
    color: str | None = None
    cloud: str | None = None
    extrinsics: str | None = None  # the topic that also carries T_world_view in the recording, if any
    frame_id: str = ""
    processing: ProcessingMapping | None = None


@dataclass(frozen=True)
class TagMapping:
    """One fiducial tag on the body: its id and T_body_tag (mm)."""

    id: int
    T_body_tag: Matrix


@dataclass(frozen=True)
class BodyPoseMapping:
    """Where T_world_body comes from: a fixed matrix, or tags seen by the external colour cameras."""

    source: PoseSourceKind
    T_world_body: Matrix | None = None  # source == "static"
    family: str | None = None  # source == "tag", e.g. "tag36h11"
    size_mm: float | None = None  # source == "tag": the tags' black-square edge length
    tags: tuple[TagMapping, ...] = ()  # source == "tag"
    topic: str | None = None  # a tracked body pose in the recording, if any
    on_missing: Literal["drop", "mark"] = "drop"  # source == "tag": a frame where no tag is seen


@dataclass(frozen=True)
class BodyMapping:
    """The soft body: name, characteristic size, prototype file, normalization cube and pose source."""

    name: str
    size_mm: float
    prototype: str  # a PLY file, relative to the mapping file's folder
    normalization_center: Matrix  # (3,) mm
    normalization_scale: float  # mm
    pose: BodyPoseMapping
    rest_shape: str | None = None  # a PLY file (vertices and triangles), relative to the mapping file's folder


@dataclass(frozen=True)
class StreamMapping:
    """One stream as recorded: where it is (topic, channel or folder), its message type, kind and role."""

    name: str
    topic: str
    type: str
    kind: StreamKind
    role: str
    frame_id: str = ""
    rate_hz: float = 0.0  # nominal; 0 = static or unknown
    parent_frame: str | None = None  # pose streams
    child_frame: str | None = None  # pose streams


@dataclass(frozen=True)
class SessionMapping:
    """One recording session: its recording file or folder and its metadata."""

    id: str
    recording: str  # relative to the mapping file's folder
    deformation: Deformation
    operator: str = ""
    date: str = ""
    notes: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)
    capture_metadata: Mapping[str, Any] = field(default_factory=dict)
    message_counts: Mapping[str, int] = field(default_factory=dict)  # stream name -> messages recorded


@dataclass(frozen=True)
class SyncMapping:
    """How to pair streams into frames: the reference topic and the largest stamp difference allowed."""

    reference: str
    tolerance_ms: float = DEFAULT_TOLERANCE_MS
    offsets_ms: Mapping[str, float] = field(default_factory=dict)  # topic -> ms added to its stamps before pairing


@dataclass(frozen=True)
class CaptureMapping:
    """The whole mapping file. Tuples keep their order: cameras stack, views decode, sessions run in it."""

    source: SourceMapping
    body: BodyMapping
    cameras: tuple[CameraMapping, ...]
    views: tuple[ViewMapping, ...]
    sessions: tuple[SessionMapping, ...]
    sync: SyncMapping
    streams: tuple[StreamMapping, ...] = ()
    version: str = MAPPING_VERSION


def default_sync(cameras: tuple[CameraMapping, ...], streams: tuple[StreamMapping, ...]) -> SyncMapping:
    """The first camera's image topic, with half its nominal period as tolerance (20 ms when unknown)."""
    reference = cameras[0].image
    rates = [stream.rate_hz for stream in streams if stream.topic == reference and stream.rate_hz > 0]
    return SyncMapping(reference, 500.0 / rates[0] if rates else DEFAULT_TOLERANCE_MS)


# ----------------------------------------------------------------------------------------------- writing


def _matrix(matrix: npt.ArrayLike) -> list[list[float]]:
    return [[float(value) for value in row] for row in np.asarray(matrix, dtype=np.float64).reshape(4, 4)]


def _without_none(table: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in table.items() if value is not None}


def _processing_table(processing: ProcessingMapping) -> dict[str, Any]:
    def pair(matrix: Matrix) -> list[list[float]]:
        return [[float(value) for value in row] for row in np.asarray(matrix, dtype=np.float64).reshape(2, 3)]

    return _without_none(
        {
            "range_mm": None if processing.range_mm is None else [float(value) for value in processing.range_mm],
            "box_mm": None if processing.box_mm is None else pair(processing.box_mm),
            "chroma_key": processing.chroma_key,
            "background_hsv": None if processing.background_hsv is None else pair(processing.background_hsv),
            "glove_hsv": [pair(glove) for glove in processing.glove_hsv] or None,
            "outlier_neighbours": processing.outlier_neighbours,
            "outlier_std_ratio": float(processing.outlier_std_ratio),
            "max_points": processing.max_points,
            "downsample": processing.downsample,
            "seed": processing.seed,
        }
    )


def _to_toml(mapping: CaptureMapping) -> dict[str, Any]:
    source = mapping.source
    body = mapping.body
    pose = body.pose
    pose_table = _without_none(
        {
            "source": pose.source,
            "T_world_body": None if pose.T_world_body is None else _matrix(pose.T_world_body),
            "family": pose.family,
            "size_mm": pose.size_mm,
            "topic": pose.topic,
            "on_missing": pose.on_missing if pose.source == "tag" else None,
        }
    )
    if pose.tags:
        pose_table["tags"] = [{"id": tag.id, "T_body_tag": _matrix(tag.T_body_tag)} for tag in pose.tags]
    document: dict[str, Any] = {
        "mapping_version": mapping.version,
        "source": _without_none(
            {
                "kind": source.kind,
                "storage": source.storage,
                "sha256": source.sha256,
                "length_unit": source.length_unit,
                "generator": source.generator,
                "rig_metadata": json.dumps(dict(source.rig_metadata), sort_keys=True),
            }
        ),
        "sync": _without_none(
            {
                "reference": mapping.sync.reference,
                "tolerance_ms": float(mapping.sync.tolerance_ms),
                "offsets_ms": {topic: float(value) for topic, value in mapping.sync.offsets_ms.items()} or None,
            }
        ),
        "order": {
            "cameras": [camera.name for camera in mapping.cameras],
            "views": [view.name for view in mapping.views],
            "sessions": [session.id for session in mapping.sessions],
        },
        "body": _without_none(
            {
                "name": body.name,
                "size_mm": float(body.size_mm),
                "prototype": body.prototype,
                "rest_shape": body.rest_shape,
                "normalization": {
                    "center": [float(value) for value in np.asarray(body.normalization_center).reshape(3)],
                    "scale": float(body.normalization_scale),
                },
                "pose": pose_table,
            }
        ),
        "cameras": {
            camera.name: {
                "image": camera.image,
                "camera_info": camera.camera_info,
                "frame_id": camera.frame_id,
                "T_body_camera": _matrix(camera.T_body_camera),
            }
            for camera in mapping.cameras
        },
        "views": {
            view.name: _without_none(
                {
                    "depth": view.depth,
                    "color": view.color,
                    "cloud": view.cloud,
                    "camera_info": view.camera_info,
                    "extrinsics": view.extrinsics,
                    "frame_id": view.frame_id,
                    "depth_scale_mm": float(view.depth_scale_mm),
                    "T_world_view": _matrix(view.T_world_view),
                    "registration": _without_none(
                        {
                            "method": view.registration.method,
                            "fitness": view.registration.fitness,
                            "rmse_mm": view.registration.rmse_mm,
                        }
                    ),
                    "processing": None if view.processing is None else _processing_table(view.processing),
                }
            )
            for view in mapping.views
        },
        "streams": {
            stream.name: _without_none(
                {
                    "topic": stream.topic,
                    "type": stream.type,
                    "kind": stream.kind,
                    "role": stream.role,
                    "frame_id": stream.frame_id,
                    "rate_hz": float(stream.rate_hz),
                    "parent_frame": stream.parent_frame,
                    "child_frame": stream.child_frame,
                }
            )
            for stream in mapping.streams
        },
        "sessions": {
            session.id: {
                "recording": session.recording,
                "deformation": session.deformation,
                "operator": session.operator,
                "date": session.date,
                "notes": session.notes,
                "metadata": json.dumps(dict(session.metadata), sort_keys=True),
                "capture_metadata": json.dumps(dict(session.capture_metadata), sort_keys=True),
                "message_counts": {name: int(count) for name, count in session.message_counts.items()},
            }
            for session in mapping.sessions
        },
    }
    if not document["streams"]:
        del document["streams"]
    return document


_FLAT_ARRAY = re.compile(r"\[\n((?:[ ]+[^\[\]\n\"]+,\n|[ ]+\"[A-Za-z0-9_.-]*\",\n)+)[ ]*\]")


def _compact_arrays(text: str) -> str:
    """Put each array of numbers or names on one line (tomli_w writes one item per line)."""
    return _FLAT_ARRAY.sub(
        lambda match: "[" + ", ".join(line.strip()[:-1] for line in match[1].splitlines()) + "]", text
    )


def mapping_text(mapping: CaptureMapping, where: str = "mapping") -> str:
    """``mapping`` as the TOML text of a mapping file."""
    try:
        document = _to_toml(mapping)
        text = tomli_w.dumps(document)
    except (TypeError, ValueError) as error:
        raise SchemaError(f"{where}: cannot write the mapping ({error}); metadata must be JSON-serialisable") from error
    compact = _compact_arrays(text)
    if tomllib.loads(compact) == document:  # one matrix row per line, when that reads back the same
        text = compact
    return f"# softprop capture mapping {mapping.version}: see schemas/mapping-1.0.md\n\n" + text


def write_mapping(path: Path, mapping: CaptureMapping) -> None:
    """Write ``mapping`` as TOML to ``path`` (through a temporary sibling, renamed at the end)."""
    text = mapping_text(mapping, str(path))
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")
    try:
        temporary.write_text(text, encoding="utf-8")
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


# ----------------------------------------------------------------------------------------------- reading

_REQUIRED: Any = object()


class _Table:
    """A TOML table being read: typed getters that name the file and key, and a check for unknown keys."""

    def __init__(self, file: Path, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise SchemaError(f"{file}: '{where}' must be a table; fix the mapping file")
        self.file, self.where, self.data = file, where, cast("dict[str, Any]", data)
        self.seen: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, problem: str) -> SchemaError:
        return SchemaError(f"{self.file}: key '{self.key(key)}' {problem}; fix the mapping file")

    def get(self, key: str, default: Any = _REQUIRED) -> Any:
        self.seen.add(key)
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise SchemaError(f"{self.file}: required key '{self.key(key)}' is missing; add it to the mapping file")
        return default

    def string(self, key: str, default: Any = _REQUIRED, *, choices: tuple[str, ...] = ()) -> Any:
        value = self.get(key, default)
        if value is None and default is None:
            return None
        if not isinstance(value, str):
            raise self.fail(key, f"must be a string, not {value!r}")
        if choices and value not in choices:
            raise self.fail(key, f"is {value!r}, not one of {', '.join(choices)}")
        return value

    def name(self, key: str, value: str) -> str:
        if not _NAME.fullmatch(value):
            raise self.fail(
                key, "is not a name (1 to 64 letters, digits, '_', '.', '-', starting with one of the first two)"
            )
        return value

    def relative_path(self, key: str, default: Any = _REQUIRED) -> Any:
        value = self.string(key, default)
        if value is None:
            return None
        parts = PurePosixPath(value).parts
        if not value or value.startswith("/") or "\\" in value or ".." in parts or ":" in value:
            raise self.fail(key, f"{value!r} must be a relative path inside the mapping's folder (no '..')")
        return value

    def number(
        self, key: str, default: Any = _REQUIRED, *, positive: bool = False, minimum: float | None = None
    ) -> Any:
        value = self.get(key, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(key, f"must be a finite number, not {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, not {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be at least {minimum}, not {value!r}")
        return float(value)

    def integer(self, key: str, value: Any, *, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(key, f"must be an integer of at least {minimum}, not {value!r}")
        return value

    def vector(self, key: str, length: int) -> Matrix:
        return self._numbers(key, self.get(key), (length,))

    def _numbers(self, key: str, value: Any, shape: tuple[int, ...]) -> Matrix:
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(key, f"must be an array of numbers of shape {shape}") from None
        flat: list[Any] = list(np.asarray(value, dtype=object).reshape(-1)) if array.shape == shape else []
        if array.shape != shape or any(isinstance(item, bool) for item in flat):
            raise self.fail(key, f"must be an array of numbers of shape {shape}, not {value!r}")
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "must hold finite numbers")
        return array

    def rigid(self, key: str) -> Matrix:
        """A 4x4 rigid transform: orthonormal rotation with determinant +1, last row 0 0 0 1."""
        matrix = self._numbers(key, self.get(key), (4, 4))
        rotation = matrix[:3, :3]
        if (
            not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
            or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5)
            or abs(np.linalg.det(rotation) - 1.0) > 1e-5
        ):
            raise self.fail(key, "is not a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)")
        return matrix

    def json_object(self, key: str) -> dict[str, Any]:
        text = self.string(key, "{}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError as error:
            raise self.fail(key, f"is not valid JSON ({error.msg})") from None
        if not isinstance(value, dict):
            raise self.fail(key, "must be a JSON object as a string")
        return value

    def table(self, key: str, *, required: bool = True) -> _Table | None:
        value = self.get(key, _REQUIRED if required else None)
        return None if value is None else _Table(self.file, self.key(key), value)

    def required_table(self, key: str) -> _Table:
        return _Table(self.file, self.key(key), self.get(key, _REQUIRED))

    def tables(self, key: str, *, required: bool = True) -> dict[str, _Table]:
        outer = self.table(key, required=required)
        if outer is None:
            return {}
        outer.seen.update(outer.data)
        return {name: _Table(self.file, outer.key(name), value) for name, value in outer.data.items()}

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise SchemaError(
                f"{self.file}: unknown key '{self.key(unknown[0])}'; remove it or check its spelling "
                "(see schemas/mapping-1.0.md)"
            )


def _check_version(file: Path, text: Any) -> str:
    if not isinstance(text, str) or not re.fullmatch(r"\d+\.\d+\.\d+", text):
        raise SchemaError(f"{file}: key 'mapping_version' must be a 'MAJOR.MINOR.PATCH' string, not {text!r}")
    major, minor, _ = (int(part) for part in text.split("."))
    known_major, known_minor, _ = (int(part) for part in MAPPING_VERSION.split("."))
    if major != known_major or minor > known_minor:
        raise VersionError(
            f"{file}: mapping_version {text} is not one this softprop-data reads ({MAPPING_VERSION}); "
            "upgrade softprop-data"
        )
    return text


def _source(root: _Table) -> SourceMapping:
    table = root.required_table("source")
    kind = table.string("kind", choices=get_args(SourceKind))
    storage = table.string("storage", None, choices=get_args(Storage))
    if kind == "rosbag2" and storage is None:
        raise table.fail("storage", "is required for rosbag2 sources (sqlite3 or mcap)")
    if kind != "rosbag2" and storage is not None:
        raise table.fail("storage", f"applies to rosbag2 sources only, not {kind}")
    sha256 = table.string("sha256")
    if not _SHA256.fullmatch(sha256):
        raise table.fail("sha256", "must be 64 lower-case hexadecimal digits")
    source = SourceMapping(
        kind=kind,
        sha256=sha256,
        storage=storage,
        length_unit=table.string("length_unit", "mm", choices=get_args(LengthUnit)),
        generator=table.string("generator", ""),
        rig_metadata=table.json_object("rig_metadata"),
    )
    table.finish()
    return source


def _pose(table: _Table) -> BodyPoseMapping:
    source = table.string("source", choices=get_args(PoseSourceKind))
    topic = table.string("topic", None)
    if source == "static":
        pose = BodyPoseMapping("static", T_world_body=table.rigid("T_world_body"), topic=topic)
    else:
        tags = []
        raw_tags = table.get("tags")
        if not isinstance(raw_tags, list) or not raw_tags:
            raise table.fail("tags", "must be a non-empty array of tables [[body.pose.tags]] with id and T_body_tag")
        for index, raw in enumerate(raw_tags):
            tag = _Table(table.file, f"{table.key('tags')}[{index}]", raw)
            tags.append(TagMapping(tag.integer("id", tag.get("id")), tag.rigid("T_body_tag")))
            tag.finish()
        ids = [tag.id for tag in tags]
        if len(set(ids)) != len(ids):
            raise table.fail("tags", f"lists a tag id twice ({sorted(ids)})")
        pose = BodyPoseMapping(
            "tag",
            family=table.string("family"),
            size_mm=table.number("size_mm", positive=True),
            tags=tuple(tags),
            topic=topic,
            on_missing=table.string("on_missing", "drop", choices=("drop", "mark")),
        )
    table.finish()
    return pose


def _body(root: _Table) -> BodyMapping:
    table = root.required_table("body")
    normalization = table.required_table("normalization")
    pose = table.required_table("pose")
    body = BodyMapping(
        name=table.string("name"),
        size_mm=table.number("size_mm", positive=True),
        prototype=table.relative_path("prototype"),
        rest_shape=table.relative_path("rest_shape", None),
        normalization_center=normalization.vector("center", 3),
        normalization_scale=normalization.number("scale", positive=True),
        pose=_pose(pose),
    )
    normalization.finish()
    table.finish()
    return body


def _camera(name: str, table: _Table) -> CameraMapping:
    camera = CameraMapping(
        name=name,
        image=table.string("image"),
        camera_info=table.string("camera_info"),
        frame_id=table.string("frame_id", ""),
        T_body_camera=table.rigid("T_body_camera"),
    )
    table.finish()
    return camera


def _pair(table: _Table, key: str, value: Any) -> Matrix:
    return table._numbers(key, value, (2, 3))


def _processing(table: _Table | None) -> ProcessingMapping | None:
    if table is None:
        return None
    defaults = ProcessingMapping()
    range_mm = table.get("range_mm", None)
    if range_mm is not None:
        low, high = (float(value) for value in table._numbers("range_mm", range_mm, (2,)))
        if not 0 <= low < high:
            raise table.fail("range_mm", "must be [min, max] with 0 <= min < max (mm)")
        range_mm = (low, high)
    box = table.get("box_mm", None)
    background = table.get("background_hsv", None)
    gloves = table.get("glove_hsv", None)
    if gloves is not None and not isinstance(gloves, list):
        raise table.fail("glove_hsv", "must be a list of [[h, s, v], [h, s, v]] ranges")
    processing = ProcessingMapping(
        range_mm=range_mm,
        box_mm=None if box is None else _pair(table, "box_mm", box),
        chroma_key=bool(table.get("chroma_key", defaults.chroma_key)),
        background_hsv=None if background is None else _pair(table, "background_hsv", background),
        glove_hsv=tuple(_pair(table, "glove_hsv", glove) for glove in gloves or ()),
        outlier_neighbours=table.integer(
            "outlier_neighbours", table.get("outlier_neighbours", defaults.outlier_neighbours)
        ),
        outlier_std_ratio=table.number("outlier_std_ratio", defaults.outlier_std_ratio, positive=True),
        max_points=table.integer("max_points", table.get("max_points", defaults.max_points), minimum=1),
        downsample=table.string("downsample", defaults.downsample, choices=("random", "voxel")),
        seed=table.integer("seed", table.get("seed", defaults.seed)),
    )
    table.finish()
    return processing


def _view(name: str, table: _Table) -> ViewMapping:
    registration = table.required_table("registration")
    view = ViewMapping(
        name=name,
        depth=table.string("depth"),
        color=table.string("color", None),
        cloud=table.string("cloud", None),
        camera_info=table.string("camera_info"),
        extrinsics=table.string("extrinsics", None),
        frame_id=table.string("frame_id", ""),
        depth_scale_mm=table.number("depth_scale_mm", 1.0, positive=True),
        T_world_view=table.rigid("T_world_view"),
        registration=RegistrationMapping(
            method=registration.string("method"),
            fitness=registration.number("fitness", None),
            rmse_mm=registration.number("rmse_mm", None, minimum=0.0),
        ),
        processing=_processing(table.table("processing", required=False)),
    )
    registration.finish()
    table.finish()
    return view


def _stream(name: str, table: _Table) -> StreamMapping:
    stream = StreamMapping(
        name=name,
        topic=table.string("topic"),
        type=table.string("type"),
        kind=table.string("kind", choices=get_args(StreamKind)),
        role=table.string("role", ""),
        frame_id=table.string("frame_id", ""),
        rate_hz=table.number("rate_hz", 0.0, minimum=0.0),
        parent_frame=table.string("parent_frame", None),
        child_frame=table.string("child_frame", None),
    )
    table.finish()
    return stream


def _session(name: str, table: _Table) -> SessionMapping:
    counts_table = table.table("message_counts", required=False)
    counts: dict[str, int] = {}
    if counts_table is not None:
        for stream, count in counts_table.data.items():
            counts[stream] = counts_table.integer(stream, count)
    session = SessionMapping(
        id=name,
        recording=table.relative_path("recording"),
        deformation=table.string("deformation", choices=get_args(Deformation)),
        operator=table.string("operator", ""),
        date=table.string("date", ""),
        notes=table.string("notes", ""),
        metadata=table.json_object("metadata"),
        capture_metadata=table.json_object("capture_metadata"),
        message_counts=counts,
    )
    table.finish()
    return session


def _ordered(order: _Table | None, key: str, names: list[str]) -> list[str]:
    """The names of a collection in the order ``[order]`` gives, or in file order without one."""
    if order is None or key not in order.data:
        return names
    listed = order.get(key)
    if not isinstance(listed, list) or sorted(map(str, listed)) != sorted(names) or len(set(listed)) != len(listed):
        raise order.fail(key, f"must list each of the [{key}] tables exactly once ({', '.join(names)}), not {listed!r}")
    return [str(name) for name in listed]


def read_mapping(path: Path) -> CaptureMapping:
    """Read and check a mapping file; raise ``SchemaError`` naming the file and key of any problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SchemaError(f"{path}: cannot read the mapping file ({error.strerror}); check the path") from error
    except UnicodeDecodeError:
        raise SchemaError(f"{path}: the mapping file is not UTF-8 text; save it as UTF-8") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SchemaError(f"{path}: not valid TOML ({error}); fix the mapping file") from None
    root = _Table(path, "", document)
    version = _check_version(path, root.get("mapping_version"))
    source = _source(root)
    body = _body(root)
    order = root.table("order", required=False)
    camera_tables = root.tables("cameras")
    view_tables = root.tables("views", required=False)
    session_tables = root.tables("sessions")
    if not camera_tables:
        raise root.fail("cameras", "must hold at least one [cameras.<name>] table")
    if not session_tables:
        raise root.fail("sessions", "must hold at least one [sessions.<id>] table")
    for collection, tables in (("cameras", camera_tables), ("views", view_tables), ("sessions", session_tables)):
        for name in tables:
            root.name(f"{collection}.{name}", name)
    cameras = tuple(_camera(name, camera_tables[name]) for name in _ordered(order, "cameras", list(camera_tables)))
    views = tuple(_view(name, view_tables[name]) for name in _ordered(order, "views", list(view_tables)))
    sessions = tuple(_session(name, session_tables[name]) for name in _ordered(order, "sessions", list(session_tables)))
    if order is not None:
        order.finish()
    streams = tuple(_stream(name, table) for name, table in root.tables("streams", required=False).items())
    sync_table = root.table("sync", required=False)
    sync = default_sync(cameras, streams)
    if sync_table is not None:
        offsets_table = sync_table.table("offsets_ms", required=False)
        offsets = {}
        if offsets_table is not None:
            offsets = {topic: float(offsets_table.number(topic)) for topic in list(offsets_table.data)}
            offsets_table.finish()
        sync = SyncMapping(
            reference=sync_table.string("reference", sync.reference),
            tolerance_ms=sync_table.number("tolerance_ms", sync.tolerance_ms, positive=True),
            offsets_ms=offsets,
        )
        sync_table.finish()
    if sync.reference not in {camera.image for camera in cameras}:
        raise root.fail(
            "sync.reference",
            f"is {sync.reference!r}, not the image topic of an internal camera ({', '.join(c.image for c in cameras)})",
        )
    root.finish()
    return CaptureMapping(
        source=source,
        body=body,
        cameras=cameras,
        views=views,
        sessions=sessions,
        sync=sync,
        streams=streams,
        version=version,
    )
