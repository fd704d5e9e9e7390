"""``convert --inspect``: what a recording (or each recording of an export folder) holds, and a starter mapping."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import numpy as np

from softprop_data.capture.mapping import (
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    LengthUnit,
    SessionMapping,
    SourceKind,
    SourceMapping,
    Storage,
    SyncMapping,
    ViewMapping,
)
from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.mapping_writer import mapping_text
from softprop_data.converters.base import TopicInfo, sha256_of_paths
from softprop_data.converters.plan import MAPPING_FILE, is_export_folder
from softprop_data.converters.signatures import read_signature
from softprop_data.converters.sources import detect_kind, open_reader
from softprop_data.records.dataset import Registration

__all__ = [
    "ExportInspection",
    "SourceInspection",
    "inspect_export",
    "inspect_path",
    "inspect_source",
    "starter_mapping",
    "starter_mapping_text",
]


@dataclass(frozen=True)
class SourceInspection:
    path: Path
    kind: str
    topics: tuple[TopicInfo, ...]

    def lines(self) -> list[str]:
        """One line per topic: name, type, count, rate and time span."""
        rows = []
        for topic in self.topics:
            span = (
                ""
                if topic.first_ns is None or topic.last_ns is None
                else f"{(topic.last_ns - topic.first_ns) / 1e9:.3f} s"
            )
            start = "" if topic.first_ns is None else str(topic.first_ns)
            rows.append(f"{topic.topic}\t{topic.type}\t{topic.count}\t{topic.rate_hz:.2f} Hz\t{span}\t{start}")
        return rows

    def to_dict(self) -> dict[str, object]:
        return {
            "path": str(self.path),
            "kind": self.kind,
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.type,
                    "count": t.count,
                    "rate_hz": t.rate_hz,
                    "first_ns": t.first_ns,
                    "last_ns": t.last_ns,
                }
                for t in self.topics
            ],
        }


def _role(topic: TopicInfo) -> str:
    text = f"{topic.topic} {topic.type}".lower()
    if "camerainfo" in text or "camera_info" in text:
        return "camera_info"
    if "depth" in text:
        return "depth"
    if "pointcloud" in text or "cloud" in text:
        return "cloud"
    if "image" in text or "color" in text or "rgb" in text:
        return "image"
    if "tf" in text or "pose" in text or "transform" in text:
        return "pose"
    return "other"


def _stem(topic: str) -> str:
    """The sensor part of a topic: '/kinect0/depth' -> 'kinect0', 'CAM0_IMAGE' -> 'cam0'."""
    parts = [part for part in re.split(r"[/_]", topic.strip("/").lower()) if part]
    return parts[0] if parts else "sensor"


def _name(text: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]", "_", text).strip("_.-") or "sensor"
    name, number = base[:60], 1
    while name in taken:
        number += 1
        name = f"{base[:56]}_{number}"
    taken.add(name)
    return name


def _storage(path: Path) -> Storage:
    """A ROS 2 bag's storage: its folder's files, or a bare file's content."""
    files = sorted(item for item in path.iterdir() if item.is_file()) if path.is_dir() else [path]
    return "mcap" if any(read_signature(item).format == "mcap" for item in files) else "sqlite3"


def starter_mapping(path: Path, kind: str, topics: Sequence[TopicInfo]) -> CaptureMapping:
    """A mapping guessed from topic names and types: every matrix is the identity, to be edited."""
    by_role: dict[str, list[TopicInfo]] = {}
    for topic in topics:
        by_role.setdefault(_role(topic), []).append(topic)
    infos = {_stem(topic.topic): topic.topic for topic in by_role.get("camera_info", [])}
    depth_stems = {_stem(topic.topic) for topic in by_role.get("depth", [])}
    taken: set[str] = set()
    identity = np.eye(4)
    views = []
    for depth in by_role.get("depth", []):
        stem = _stem(depth.topic)
        color = next((t.topic for t in by_role.get("image", []) if _stem(t.topic) == stem), None)
        views.append(
            ViewMapping(
                name=_name(stem, taken),
                depth=depth.topic,
                camera_info=infos.get(stem, f"{depth.topic}_camera_info"),
                T_world_view=identity,
                registration=Registration("unknown"),
                color=color,
            )
        )
    cameras = [
        CameraMapping(
            name=_name(_stem(image.topic), taken),
            image=image.topic,
            camera_info=infos.get(_stem(image.topic), f"{image.topic}_camera_info"),
            T_body_camera=identity,
        )
        for image in by_role.get("image", [])
        if _stem(image.topic) not in depth_stems
    ]
    source_kind: SourceKind = "raw"
    for known in get_args(SourceKind):
        if kind == known:
            source_kind = known
    storage = _storage(path) if source_kind == "rosbag2" else None
    length_unit: LengthUnit = "m" if source_kind in ("rosbag1", "rosbag2") else "mm"
    reference = cameras[0].image if cameras else ""
    return CaptureMapping(
        source=SourceMapping(
            source_kind, sha256_of_paths([path]), storage, length_unit, "softprop-data convert --inspect"
        ),
        body=BodyMapping(
            "body", 100.0, "body_prototype.ply", np.zeros(3), 100.0, BodyPoseMapping("static", T_world_body=identity)
        ),
        cameras=tuple(cameras),
        views=tuple(views),
        sessions=(SessionMapping(id=_name(path.stem or "s01", set()), recording=path.name, deformation="free"),),
        sync=SyncMapping(reference),
    )


def inspect_source(
    path: str | os.PathLike[str], kind: str | None = None, type_paths: Sequence[Path] = ()
) -> SourceInspection:
    """Every topic of the recording at ``path`` with its type, count, rate and span."""
    source = Path(path)
    kind = kind or detect_kind(source)
    with open_reader(source, kind, type_paths=type_paths) as reader:
        topics = tuple(reader.topics())
    return SourceInspection(source, kind, topics)


@dataclass(frozen=True)
class ExportInspection:
    """Each session recording of an export folder, inspected, and the folder's mapping file."""

    mapping: Path
    recordings: tuple[SourceInspection, ...]

    def to_json(self) -> list[dict[str, object]]:
        return [inspection.to_dict() for inspection in self.recordings]


def inspect_export(folder: str | os.PathLike[str]) -> ExportInspection:
    """Each session recording of an export folder (one holding mapping.toml), inspected."""
    mapping_file = Path(folder) / MAPPING_FILE
    mapping = read_mapping(mapping_file)
    recordings = tuple(
        inspect_source(Path(folder) / session.recording, mapping.source.kind) for session in mapping.sessions
    )
    return ExportInspection(mapping_file, recordings)


def inspect_path(path: str | os.PathLike[str], type_paths: Sequence[Path] = ()) -> SourceInspection | ExportInspection:
    """An export folder's recordings where ``path`` is one, else the one recording at ``path``."""
    if is_export_folder(Path(path)):
        return inspect_export(path)
    return inspect_source(path, type_paths=type_paths)


def starter_mapping_text(inspection: SourceInspection) -> str:
    mapping = starter_mapping(inspection.path, inspection.kind, inspection.topics)
    notes = (
        "# A starter mapping guessed from the topic names: check every topic, replace the identity matrices\n"
        "# (T_body_camera, T_world_view, T_world_body) with your calibration in mm, set the body's name,\n"
        "# size_mm, normalization and prototype PLY, and each session's deformation.\n"
    )
    return notes + mapping_text(mapping)
