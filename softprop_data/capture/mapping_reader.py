"""Reading a mapping file: ``read_mapping`` parses the TOML and checks every key, naming the file and key at fault."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, get_args

import numpy as np

from softprop_data.capture.mapping import (
    HSV_MAX,
    MAPPING_VERSION,
    MAX_DEPTH_SCALE_MM,
    MAX_GLOVES,
    MAX_LENGTH_MM,
    MAX_OFFSET_MS,
    MAX_OUTLIER_NEIGHBOURS,
    MAX_OUTLIER_STD_RATIO,
    MAX_POINTS,
    MAX_RATE_HZ,
    MAX_TAG_ID,
    MAX_TOLERANCE_MS,
    MIN_RATE_HZ,
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    Deformation,
    LengthUnit,
    Matrix,
    PoseSourceKind,
    ProcessingMapping,
    SessionMapping,
    SourceKind,
    SourceMapping,
    Storage,
    StreamMapping,
    SyncMapping,
    TagMapping,
    ViewMapping,
    default_sync,
)
from softprop_data.capture.toml_table import TomlTable
from softprop_data.errors import SchemaError, VersionError
from softprop_data.records.dataset import Registration
from softprop_data.records.messages import StreamKind
from softprop_data.textio import load_toml, read_text

__all__ = ["read_mapping"]

_SHA256 = re.compile(r"[0-9a-f]{64}")
MAPPING_LIMIT_BYTES = 4 * 1024 * 1024
"""4 MiB: a mapping of thousands of sessions and streams is well under 1 MiB."""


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


def _source(root: TomlTable) -> SourceMapping:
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


def _pose(table: TomlTable) -> BodyPoseMapping:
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
            tag = TomlTable(table.file, f"{table.key('tags')}[{index}]", raw)
            tags.append(TagMapping(tag.integer("id", tag.get("id"), maximum=MAX_TAG_ID), tag.rigid("T_body_tag")))
            tag.finish()
        ids = [tag.id for tag in tags]
        if len(set(ids)) != len(ids):
            raise table.fail("tags", f"lists a tag id twice ({sorted(ids)})")
        pose = BodyPoseMapping(
            "tag",
            family=table.string("family"),
            size_mm=table.number("size_mm", positive=True, maximum=MAX_LENGTH_MM),
            tags=tuple(tags),
            topic=topic,
            on_missing=table.string("on_missing", "drop", choices=("drop", "mark")),
        )
    table.finish()
    return pose


def _body(root: TomlTable) -> BodyMapping:
    table = root.required_table("body")
    normalization = table.required_table("normalization")
    pose = table.required_table("pose")
    body = BodyMapping(
        name=table.string("name"),
        size_mm=table.number("size_mm", positive=True, maximum=MAX_LENGTH_MM),
        prototype=table.relative_path("prototype"),
        rest_shape=table.relative_path("rest_shape", None),
        normalization_center=normalization.vector("center", 3, bound=MAX_LENGTH_MM),
        normalization_scale=normalization.number("scale", positive=True, maximum=MAX_LENGTH_MM),
        pose=_pose(pose),
    )
    normalization.finish()
    table.finish()
    return body


def _camera(name: str, table: TomlTable) -> CameraMapping:
    camera = CameraMapping(
        name=name,
        image=table.string("image"),
        camera_info=table.string("camera_info"),
        frame_id=table.string("frame_id", ""),
        T_body_camera=table.rigid("T_body_camera"),
    )
    table.finish()
    return camera


def _box(table: TomlTable, value: Any) -> Matrix:
    box = table.numbers("box_mm", value, (2, 3), bound=MAX_LENGTH_MM)
    if not np.all(box[0] < box[1]):
        raise table.fail("box_mm", "must be [[min x, y, z], [max x, y, z]] with each min below its max (mm)")
    return box


def _hsv(table: TomlTable, key: str, value: Any) -> Matrix:
    """An OpenCV HSV range [[h, s, v], [h, s, v]]: hue 0..179 (low > high wraps through red), S and V 0..255."""
    pair = table.numbers(key, value, (2, 3))
    if np.any(pair < 0) or np.any(pair > np.asarray(HSV_MAX)) or np.any(pair[0, 1:] > pair[1, 1:]):
        raise table.fail(key, "must be [[h, s, v], [h, s, v]] with h 0..179, s and v 0..255, low s and v <= high")
    return pair


def _range(table: TomlTable) -> tuple[float, float] | None:
    range_mm = table.get("range_mm", None)
    if range_mm is None:
        return None
    low, high = (float(value) for value in table.numbers("range_mm", range_mm, (2,)))
    if not 0 <= low < high <= MAX_LENGTH_MM:
        raise table.fail("range_mm", f"must be [min, max] with 0 <= min < max <= {MAX_LENGTH_MM:g} (mm)")
    return low, high


def _gloves(table: TomlTable) -> tuple[Matrix, ...]:
    gloves = table.get("glove_hsv", None)
    if gloves is not None and (not isinstance(gloves, list) or len(gloves) > MAX_GLOVES):
        raise table.fail("glove_hsv", f"must be a list of at most {MAX_GLOVES} [[h, s, v], [h, s, v]] ranges")
    return tuple(_hsv(table, "glove_hsv", glove) for glove in gloves or ())


def _processing(table: TomlTable | None) -> ProcessingMapping | None:
    if table is None:
        return None
    defaults = ProcessingMapping()
    box = table.get("box_mm", None)
    background = table.get("background_hsv", None)
    chroma_key = table.get("chroma_key", defaults.chroma_key)
    if not isinstance(chroma_key, bool):
        raise table.fail("chroma_key", f"must be true or false, not {chroma_key!r}")
    processing = ProcessingMapping(
        range_mm=_range(table),
        box_mm=None if box is None else _box(table, box),
        chroma_key=chroma_key,
        background_hsv=None if background is None else _hsv(table, "background_hsv", background),
        glove_hsv=_gloves(table),
        outlier_neighbours=table.integer(
            "outlier_neighbours",
            table.get("outlier_neighbours", defaults.outlier_neighbours),
            maximum=MAX_OUTLIER_NEIGHBOURS,
        ),
        outlier_std_ratio=table.number(
            "outlier_std_ratio", defaults.outlier_std_ratio, positive=True, maximum=MAX_OUTLIER_STD_RATIO
        ),
        max_points=table.integer(
            "max_points", table.get("max_points", defaults.max_points), minimum=1, maximum=MAX_POINTS
        ),
        downsample=table.string("downsample", defaults.downsample, choices=("random", "voxel")),
        seed=table.integer("seed", table.get("seed", defaults.seed)),
    )
    table.finish()
    return processing


def _view(name: str, table: TomlTable) -> ViewMapping:
    registration = table.required_table("registration")
    view = ViewMapping(
        name=name,
        depth=table.string("depth"),
        color=table.string("color", None),
        cloud=table.string("cloud", None),
        camera_info=table.string("camera_info"),
        extrinsics=table.string("extrinsics", None),
        frame_id=table.string("frame_id", ""),
        depth_scale_mm=table.number("depth_scale_mm", 1.0, positive=True, maximum=MAX_DEPTH_SCALE_MM),
        T_world_view=table.rigid("T_world_view"),
        registration=Registration(
            method=registration.string("method"),
            fitness=registration.number("fitness", None, minimum=0.0, maximum=1.0),
            rmse_mm=registration.number("rmse_mm", None, minimum=0.0, maximum=MAX_LENGTH_MM),
        ),
        processing=_processing(table.table("processing", required=False)),
    )
    registration.finish()
    table.finish()
    return view


def _stream(name: str, table: TomlTable) -> StreamMapping:
    stream = StreamMapping(
        name=name,
        topic=table.string("topic"),
        type=table.string("type"),
        kind=table.string("kind", choices=get_args(StreamKind)),
        role=table.string("role", ""),
        frame_id=table.string("frame_id", ""),
        rate_hz=_rate(table),
        parent_frame=table.string("parent_frame", None),
        child_frame=table.string("child_frame", None),
    )
    table.finish()
    return stream


def _rate(table: TomlTable) -> float:
    rate: float = table.number("rate_hz", 0.0, minimum=0.0, maximum=MAX_RATE_HZ)
    if 0 < rate < MIN_RATE_HZ:
        raise table.fail("rate_hz", f"must be 0 (static or unknown) or at least {MIN_RATE_HZ:g} Hz, not {rate!r}")
    return rate


def _session(name: str, table: TomlTable) -> SessionMapping:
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


def _ordered(order: TomlTable | None, key: str, names: list[str]) -> list[str]:
    """The names of a collection in the order ``[order]`` gives, or in file order without one."""
    if order is None or key not in order.data:
        return names
    listed = order.get(key)
    if not isinstance(listed, list) or sorted(map(str, listed)) != sorted(names) or len(set(listed)) != len(listed):
        raise order.fail(key, f"must list each of the [{key}] tables exactly once ({', '.join(names)}), not {listed!r}")
    return [str(name) for name in listed]


def _paired(cameras: tuple[CameraMapping, ...], views: tuple[ViewMapping, ...]) -> list[str]:
    """The topics a conversion pairs into frames: camera images, and each view's depth (or cloud) and colour."""
    topics = [camera.image for camera in cameras]
    for view in views:
        topics += [topic for topic in (view.depth, view.cloud, view.color) if topic]
    return topics


def _sync(table: TomlTable | None, default: SyncMapping, paired: list[str]) -> SyncMapping:
    if table is None:
        return default
    offsets_table = table.table("offsets_ms", required=False)
    offsets = {}
    if offsets_table is not None:
        for topic in list(offsets_table.data):
            if topic not in paired:
                raise offsets_table.fail(topic, f"is not a topic the conversion pairs ({', '.join(paired)})")
            offsets[topic] = float(offsets_table.number(topic, minimum=-MAX_OFFSET_MS, maximum=MAX_OFFSET_MS))
        offsets_table.finish()
    sync = SyncMapping(
        reference=table.string("reference", default.reference),
        tolerance_ms=table.number("tolerance_ms", default.tolerance_ms, positive=True, maximum=MAX_TOLERANCE_MS),
        offsets_ms=offsets,
    )
    table.finish()
    return sync


def read_mapping(path: Path) -> CaptureMapping:
    """Read and check a mapping file; raise ``SchemaError`` naming the file and key of any problem."""
    path = Path(path)
    text = read_text(path, what="mapping file", limit=MAPPING_LIMIT_BYTES, error=SchemaError)
    root = TomlTable(path, "", load_toml(text, source=str(path), what="mapping file", error=SchemaError))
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
    body_topic = [] if body.pose.topic is None else [body.pose.topic]
    sync = _sync(
        root.table("sync", required=False), default_sync(cameras, streams), _paired(cameras, views) + body_topic
    )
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
