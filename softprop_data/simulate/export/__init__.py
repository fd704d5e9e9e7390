"""Write a rig recording as a real rig would have recorded it, with a ``mapping.toml`` beside it.

``export_recording`` writes one recording per session (ROS 1 bags, ROS 2 bags with sqlite3 or
mcap storage, LCM logs, or raw capture folders), the rig files the mapping refers to (the body
prototype as PLY), and ``mapping.toml`` (``schemas/mapping-1.0.md``), which says what every topic
means so that a converter can turn the export back into a softprop dataset. Messages are
streamed: a session is never held in memory. The folder is built under a temporary sibling and
renamed at the end, so a failure leaves no partial export.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from softprop_data import __version__
from softprop_data._atomic import temporary_sibling
from softprop_data.capture.mapping import (
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    ProcessingMapping,
    RegistrationMapping,
    SessionMapping,
    SourceMapping,
    StreamMapping,
    TagMapping,
    ViewMapping,
    default_sync,
    write_mapping,
)
from softprop_data.capture.ply import write_ply
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import NAME_PATTERN
from softprop_data.records.messages import StreamKind, StreamSpec
from softprop_data.simulate.export._common import SessionExporter, StreamRecord, export_session
from softprop_data.simulate.export._lcm import LcmExporter
from softprop_data.simulate.export._raw import RawExporter
from softprop_data.simulate.export._ros import RosExporter
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["MAPPING_FILE", "ExportFormat", "export_recording"]

ExportFormat = Literal["raw", "rosbag1", "rosbag2", "mcap", "lcm"]
MAPPING_FILE = "mapping.toml"
PROTOTYPE_FILE = "body_prototype.ply"
REST_SHAPE_FILE = "body_rest.ply"
_SOURCE_KIND: dict[str, Literal["raw", "rosbag1", "rosbag2", "lcm"]] = {
    "raw": "raw",
    "rosbag1": "rosbag1",
    "rosbag2": "rosbag2",
    "mcap": "rosbag2",
    "lcm": "lcm",
}
_CAMERA_KINDS: tuple[StreamKind, ...] = ("image", "camera_info")
_VIEW_KINDS: tuple[StreamKind, ...] = ("depth", "camera_info")


def _exporter(fmt: ExportFormat, root: Path, session: SessionRecording, rig: RigDescription) -> SessionExporter:
    if fmt == "raw":
        return RawExporter(root, session, rig)
    if fmt == "lcm":
        return LcmExporter(root, session, rig)
    return RosExporter(root, session, rig, fmt)


def _role_stream(session: SessionRecording, role: str, kinds: tuple[StreamKind, ...]) -> StreamSpec | None:
    found = [spec for spec in session.header.streams if spec.role == role and spec.kind in kinds]
    if len(found) > 1:
        raise ConversionError(
            f"session {session.info.id}: streams {', '.join(repr(spec.name) for spec in found)} all have role "
            f"{role!r} and kind {'/'.join(kinds)}; give each sensor output one stream"
        )
    return found[0] if found else None


def _check_plan(rig: RigDescription, sessions: Sequence[SessionRecording], source_sha256: str) -> None:
    """Refuse, before writing anything, what the mapping could not describe."""
    if not re.fullmatch(r"[0-9a-f]{64}", source_sha256):
        raise ConversionError(f"source_sha256 {source_sha256!r} is not 64 lower-case hexadecimal digits; pass a sha256")
    if not sessions:
        raise ConversionError("no sessions to export; pass at least one SessionRecording")
    if not rig.cameras:
        raise ConversionError("the rig has no internal camera; a mapping needs at least one")
    if rig.pose_source == "static" and rig.static_body_pose is None:
        raise ConversionError("the rig's pose_source is 'static' but static_body_pose is None; give T_world_body")
    if rig.pose_source == "tag" and (rig.tags is None or not rig.tags.poses):
        raise ConversionError("the rig's pose_source is 'tag' but it has no TagLayout poses; give the tags")
    ids = [session.info.id for session in sessions]
    for session_id in ids:
        if not NAME_PATTERN.fullmatch(session_id) or session_id in (MAPPING_FILE, PROTOTYPE_FILE, REST_SHAPE_FILE):
            raise ConversionError(
                f"session id {session_id!r} cannot name a recording; use letters, digits, '_', '.', '-'"
            )
    if len(set(ids)) != len(ids):
        raise ConversionError(f"session ids repeat ({', '.join(ids)}); give each session its own id")
    cameras = {camera.name for camera in rig.cameras}
    views = {view.name for view in rig.views}
    for session in sessions:
        names = [spec.name for spec in session.header.streams]
        if len(set(names)) != len(names):
            raise ConversionError(f"session {session.info.id}: CaptureHeader.streams lists a stream name twice")
        for spec in session.header.streams:
            kind, _, name = spec.role.partition(":")
            known = {"internal": cameras, "external": views, "extrinsics": views}.get(kind)
            if known is not None and name not in known:
                raise ConversionError(
                    f"session {session.info.id}: stream {spec.name!r} has role {spec.role!r}, but the rig has no "
                    f"{'camera' if kind == 'internal' else 'view'} {name!r}; fix the role or the rig"
                )
        for camera in rig.cameras:
            for kind_name in _CAMERA_KINDS:
                if _role_stream(session, f"internal:{camera.name}", (kind_name,)) is None:
                    raise ConversionError(
                        f"session {session.info.id}: camera {camera.name!r} has no {kind_name} stream; add a "
                        f"StreamSpec of kind {kind_name!r} and role 'internal:{camera.name}'"
                    )
        for view in rig.views:
            for kind_name in _VIEW_KINDS:
                if _role_stream(session, f"external:{view.name}", (kind_name,)) is None:
                    raise ConversionError(
                        f"session {session.info.id}: view {view.name!r} has no {kind_name} stream; add a "
                        f"StreamSpec of kind {kind_name!r} and role 'external:{view.name}'"
                    )


def _merge_streams(records: dict[str, list[StreamRecord]]) -> dict[str, StreamMapping]:
    """One entry per stream name; sessions must agree on where each stream went."""
    merged: dict[str, StreamMapping] = {}
    for name, entries in records.items():
        first = entries[0]
        for other in entries[1:]:
            if (other.topic, other.type, other.spec.kind, other.spec.role) != (
                first.topic,
                first.type,
                first.spec.kind,
                first.spec.role,
            ):
                raise ConversionError(
                    f"stream {name!r} is {first.type} on {first.topic!r} (role {first.spec.role!r}) in one session "
                    f"and {other.type} on {other.topic!r} (role {other.spec.role!r}) in another; "
                    "the mapping needs one meaning per stream"
                )
        parent = next((entry.parent_frame for entry in entries if entry.parent_frame is not None), None)
        child = next((entry.child_frame for entry in entries if entry.child_frame is not None), None)
        merged[name] = StreamMapping(
            name=name,
            topic=first.topic,
            type=first.type,
            kind=first.spec.kind,
            role=first.spec.role,
            frame_id=first.spec.frame_id,
            rate_hz=float(first.spec.rate_hz),
            parent_frame=parent,
            child_frame=child,
        )
    return merged


def _topic(
    streams: dict[str, StreamMapping], sessions: Sequence[SessionRecording], role: str, kinds: tuple[StreamKind, ...]
) -> StreamMapping | None:
    """The stream of a role and kind (the same in every session that has it)."""
    names = {spec.name for session in sessions if (spec := _role_stream(session, role, kinds)) is not None}
    if len(names) > 1:
        raise ConversionError(
            f"role {role!r} ({'/'.join(kinds)}) is carried by different streams in different sessions "
            f"({', '.join(sorted(names))}); use the same stream name in every session"
        )
    return streams[names.pop()] if names else None


def _mapping(
    fmt: ExportFormat,
    rig: RigDescription,
    sessions: Sequence[SessionRecording],
    records: dict[str, list[StreamRecord]],
    recordings: dict[str, str],
    counts: dict[str, dict[str, int]],
    source_sha256: str,
) -> CaptureMapping:
    streams = _merge_streams(records)

    def required(role: str, kinds: tuple[StreamKind, ...]) -> StreamMapping:
        stream = _topic(streams, sessions, role, kinds)
        if stream is None:
            raise ConversionError(f"no session carries a {'/'.join(kinds)} stream for role {role!r}; add one")
        return stream

    def optional(role: str, kinds: tuple[StreamKind, ...]) -> str | None:
        stream = _topic(streams, sessions, role, kinds)
        return None if stream is None else stream.topic

    cameras = []
    for camera in rig.cameras:
        image = required(f"internal:{camera.name}", ("image",))
        cameras.append(
            CameraMapping(
                name=camera.name,
                image=image.topic,
                camera_info=required(f"internal:{camera.name}", ("camera_info",)).topic,
                frame_id=image.frame_id,
                T_body_camera=np.asarray(camera.pose, dtype=np.float64),
            )
        )
    views = []
    for view in rig.views:
        depth = required(f"external:{view.name}", ("depth",))
        registration = view.registration
        views.append(
            ViewMapping(
                name=view.name,
                depth=depth.topic,
                color=optional(f"external:{view.name}", ("color", "image")),
                cloud=optional(f"external:{view.name}", ("cloud",)),
                camera_info=required(f"external:{view.name}", ("camera_info",)).topic,
                extrinsics=optional(f"extrinsics:{view.name}", ("pose",)),
                frame_id=depth.frame_id,
                depth_scale_mm=float(view.depth_scale_mm),
                T_world_view=np.asarray(view.extrinsics, dtype=np.float64),
                registration=RegistrationMapping(
                    method=registration.method,
                    fitness=None if registration.fitness is None else float(registration.fitness),
                    rmse_mm=None if registration.rmse_mm is None else float(registration.rmse_mm),
                ),
                # the curtain and the gloves are keyed out and each frame kept to the simulator's size
                processing=ProcessingMapping(max_points=int(rig.extra.get("max_points", 4096))),
            )
        )
    tracked = optional("body_pose", ("pose",))
    if rig.static_body_pose is not None and rig.pose_source == "static":
        pose = BodyPoseMapping("static", T_world_body=np.asarray(rig.static_body_pose, dtype=np.float64), topic=tracked)
    elif rig.tags is not None:
        pose = BodyPoseMapping(
            "tag",
            family=rig.tags.family,
            size_mm=float(rig.tags.size_mm),
            tags=tuple(
                TagMapping(int(tag), np.asarray(matrix, dtype=np.float64))
                for tag, matrix in sorted(rig.tags.poses.items())
            ),
            topic=tracked,
        )
    else:
        raise ConversionError(f"the rig's pose_source is {rig.pose_source!r} without its matrix or tags")
    body = BodyMapping(
        name=rig.body_name,
        size_mm=float(rig.body_size_mm),
        prototype=PROTOTYPE_FILE,
        rest_shape=None if rig.rest_shape is None else REST_SHAPE_FILE,
        normalization_center=np.asarray(rig.normalization.center, dtype=np.float64).reshape(3),
        normalization_scale=float(rig.normalization.scale),
        pose=pose,
    )
    session_mappings = tuple(
        SessionMapping(
            id=session.info.id,
            recording=recordings[session.info.id],
            deformation=session.info.deformation,
            operator=session.info.operator,
            date=session.info.date,
            notes=session.info.notes,
            metadata=dict(session.info.metadata),
            capture_metadata=dict(session.header.metadata),
            message_counts=counts[session.info.id],
        )
        for session in sessions
    )
    stream_mappings = tuple(streams.values())
    camera_mappings = tuple(cameras)
    return CaptureMapping(
        source=SourceMapping(
            kind=_SOURCE_KIND[fmt],
            sha256=source_sha256,
            storage="sqlite3" if fmt == "rosbag2" else "mcap" if fmt == "mcap" else None,
            length_unit="m" if fmt in ("rosbag1", "rosbag2", "mcap") else "mm",
            generator=f"softprop-data {__version__} simulate export ({fmt})",
            rig_metadata=dict(rig.extra),
        ),
        body=body,
        cameras=camera_mappings,
        views=tuple(views),
        sessions=session_mappings,
        sync=replace(
            default_sync(camera_mappings, stream_mappings),
            offsets_ms={
                streams[name].topic: float(offset)
                for name, offset in dict(rig.extra.get("clock_offsets_ms", {})).items()
                if name in streams
            },
        ),
        streams=stream_mappings,
    )


def _prepare_destination(folder: Path, overwrite: bool) -> None:
    if folder.exists() and not folder.is_dir():
        raise ConversionError(f"{folder} exists and is not a folder; choose another export folder")
    if folder.is_dir() and any(folder.iterdir()) and not overwrite:
        raise ConversionError(f"{folder} exists and is not empty; choose another folder or pass overwrite=True")


def export_recording(
    folder: Path,
    fmt: ExportFormat,
    rig: RigDescription,
    sessions: Sequence[SessionRecording],
    *,
    source_sha256: str,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    side_files: Mapping[str, Callable[[Path], None]] | None = None,
) -> Path:
    """Write ``sessions`` in format ``fmt`` into ``folder`` with a ``mapping.toml``; return ``folder``.

    ``side_files`` maps file names to functions that write them (given the path) inside the
    export before it is renamed into place, for example the simulator's truth file.

    ``folder`` is created; an existing non-empty one is refused unless ``overwrite``, and then
    replaced only once the new export is complete. ``progress`` is called with 1 after each message
    written (so ``tqdm.update`` fits). ``source_sha256`` is what the recording was made from (the
    simulator's configuration); the mapping records it.
    """
    folder = Path(folder)
    if fmt not in get_args(ExportFormat):
        raise ConversionError(f"unknown export format {fmt!r}; choose one of {', '.join(get_args(ExportFormat))}")
    _prepare_destination(folder, overwrite)
    _check_plan(rig, sessions, source_sha256)
    folder.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_sibling(folder)
    try:
        temporary.mkdir()
        write_ply(temporary / PROTOTYPE_FILE, rig.prototype)
        if rig.rest_shape is not None:
            write_ply(temporary / REST_SHAPE_FILE, rig.rest_shape, faces=rig.rest_faces)
        records: dict[str, list[StreamRecord]] = {}
        recordings: dict[str, str] = {}
        counts: dict[str, dict[str, int]] = {}
        for session in sessions:
            exporter = _exporter(fmt, temporary, session, rig)
            written = export_session(exporter, progress)
            recordings[session.info.id] = exporter.recording
            counts[session.info.id] = {spec.name: written[spec.name].count for spec in session.header.streams}
            for spec in session.header.streams:
                records.setdefault(spec.name, []).append(written[spec.name])
        write_mapping(
            temporary / MAPPING_FILE, _mapping(fmt, rig, sessions, records, recordings, counts, source_sha256)
        )
        for name, write in (side_files or {}).items():
            write(temporary / name)
        _prepare_destination(folder, overwrite)
        if folder.exists():
            previous = temporary_sibling(folder)
            os.replace(folder, previous)
            try:
                os.replace(temporary, folder)
            except BaseException:
                os.replace(previous, folder)
                raise
            shutil.rmtree(previous, ignore_errors=True)
        else:
            os.replace(temporary, folder)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return folder
