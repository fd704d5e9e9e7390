"""Reading a mapping file: ``read_mapping`` parses the TOML and checks every key, naming the file and key at fault."""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any, get_args

from softprop_data.capture.mapping import (
    MAPPING_VERSION,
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

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["read_mapping"]

_SHA256 = re.compile(r"[0-9a-f]{64}")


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


def _body(root: TomlTable) -> BodyMapping:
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


def _pair(table: TomlTable, key: str, value: Any) -> Matrix:
    return table.numbers(key, value, (2, 3))


def _processing(table: TomlTable | None) -> ProcessingMapping | None:
    if table is None:
        return None
    defaults = ProcessingMapping()
    range_mm = table.get("range_mm", None)
    if range_mm is not None:
        low, high = (float(value) for value in table.numbers("range_mm", range_mm, (2,)))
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
        depth_scale_mm=table.number("depth_scale_mm", 1.0, positive=True),
        T_world_view=table.rigid("T_world_view"),
        registration=Registration(
            method=registration.string("method"),
            fitness=registration.number("fitness", None),
            rmse_mm=registration.number("rmse_mm", None, minimum=0.0),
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
        rate_hz=table.number("rate_hz", 0.0, minimum=0.0),
        parent_frame=table.string("parent_frame", None),
        child_frame=table.string("child_frame", None),
    )
    table.finish()
    return stream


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
    root = TomlTable(path, "", document)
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
