"""The ``mapping.toml`` of an export: what every topic of the recordings means, built from the rig and streams.

Each stream's role (``internal:<camera>``, ``external:<view>``, ``extrinsics:<view>``, ``body_pose``)
and kind say which camera or view it belongs to; the exporters say which topic and message type
it went to (``StreamRecord``). Sessions must agree on both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Literal

import numpy as np

from softprop_data import __version__
from softprop_data.capture.mapping import (
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    ProcessingMapping,
    SessionMapping,
    SourceMapping,
    StreamMapping,
    TagMapping,
    ViewMapping,
    default_sync,
)
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import Registration
from softprop_data.records.messages import StreamKind, StreamSpec
from softprop_data.simulate.export._common import StreamRecord
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["MAPPING_FILE", "PROTOTYPE_FILE", "REST_SHAPE_FILE", "ExportFormat", "export_mapping", "role_stream"]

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


def role_stream(session: SessionRecording, role: str, kinds: tuple[StreamKind, ...]) -> StreamSpec | None:
    found = [spec for spec in session.header.streams if spec.role == role and spec.kind in kinds]
    if len(found) > 1:
        raise ConversionError(
            f"session {session.info.id}: streams {', '.join(repr(spec.name) for spec in found)} all have role "
            f"{role!r} and kind {'/'.join(kinds)}; give each sensor output one stream"
        )
    return found[0] if found else None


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
    names = {spec.name for session in sessions if (spec := role_stream(session, role, kinds)) is not None}
    if len(names) > 1:
        raise ConversionError(
            f"role {role!r} ({'/'.join(kinds)}) is carried by different streams in different sessions "
            f"({', '.join(sorted(names))}); use the same stream name in every session"
        )
    return streams[names.pop()] if names else None


def export_mapping(
    fmt: ExportFormat,
    rig: RigDescription,
    sessions: Sequence[SessionRecording],
    records: dict[str, list[StreamRecord]],
    recordings: dict[str, str],
    counts: dict[str, dict[str, int]],
    source_sha256: str,
) -> CaptureMapping:
    """The mapping of an export: what every topic of every session's recording means."""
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
                registration=Registration(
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
