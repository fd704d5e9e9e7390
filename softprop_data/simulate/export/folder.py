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
from pathlib import Path
from typing import get_args

from softprop_data._atomic import temporary_sibling
from softprop_data.capture.mapping_writer import write_mapping
from softprop_data.capture.ply import write_ply
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import NAME_PATTERN
from softprop_data.records.messages import StreamKind
from softprop_data.simulate.export._common import SessionExporter, StreamRecord, export_session
from softprop_data.simulate.export._lcm import LcmExporter
from softprop_data.simulate.export._mapping import (
    MAPPING_FILE,
    PROTOTYPE_FILE,
    REST_SHAPE_FILE,
    ExportFormat,
    export_mapping,
    role_stream,
)
from softprop_data.simulate.export._raw import RawExporter
from softprop_data.simulate.export._ros import RosExporter
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["export_recording"]

_CAMERA_KINDS: tuple[StreamKind, ...] = ("image", "camera_info")
_VIEW_KINDS: tuple[StreamKind, ...] = ("depth", "camera_info")


def _exporter(fmt: ExportFormat, root: Path, session: SessionRecording, rig: RigDescription) -> SessionExporter:
    if fmt == "raw":
        return RawExporter(root, session, rig)
    if fmt == "lcm":
        return LcmExporter(root, session, rig)
    return RosExporter(root, session, rig, fmt)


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
        needs = [("camera", camera.name, "internal", _CAMERA_KINDS) for camera in rig.cameras]
        needs += [("view", view.name, "external", _VIEW_KINDS) for view in rig.views]
        for noun, name, side, kinds in needs:
            for kind_name in kinds:
                if role_stream(session, f"{side}:{name}", (kind_name,)) is None:
                    raise ConversionError(
                        f"session {session.info.id}: {noun} {name!r} has no {kind_name} stream; add a "
                        f"StreamSpec of kind {kind_name!r} and role '{side}:{name}'"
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
            temporary / MAPPING_FILE, export_mapping(fmt, rig, sessions, records, recordings, counts, source_sha256)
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
