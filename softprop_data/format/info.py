"""``describe``: what a softprop file holds, for ``softprop-data info``."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from softprop_data.format.reader import open_dataset
from softprop_data.format.validate import require_valid

__all__ = [
    "CameraSummary",
    "DatasetSummary",
    "SessionSummary",
    "ViewSummary",
    "describe",
    "human_bytes",
    "summary_text",
]


@dataclass(frozen=True)
class CameraSummary:
    name: str
    width: int
    height: int
    encoding: str


@dataclass(frozen=True)
class ViewSummary:
    name: str
    width: int
    height: int
    registration_method: str
    frames_present: int
    points: int


@dataclass(frozen=True)
class SessionSummary:
    id: str
    frames: int
    deformation: str
    operator: str
    date: str
    duration_s: float
    stored_bytes: int


@dataclass(frozen=True)
class DatasetSummary:
    path: str
    name: str
    schema_version: str
    writer: str
    created_utc: str
    source_kind: str
    fingerprint: str
    body: str
    body_size_mm: float
    prototype_points: int
    cameras: tuple[CameraSummary, ...]
    views: tuple[ViewSummary, ...]
    sessions: tuple[SessionSummary, ...]
    frames: int
    points: int
    file_bytes: int
    stored_bytes_by_group: dict[str, int]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def stored_bytes(node: h5py.Group | h5py.Dataset) -> int:
    """Bytes the datasets under ``node`` take on disk (after compression)."""
    if isinstance(node, h5py.Dataset):
        return int(node.id.get_storage_size())
    sizes: list[int] = []
    node.visititems(
        lambda _name, item: sizes.append(int(item.id.get_storage_size())) if isinstance(item, h5py.Dataset) else None
    )
    return sum(sizes)


def describe(path: str | os.PathLike[str]) -> DatasetSummary:
    """Summarise the file at ``path``; refuse it with the first problem unless it is valid.

    The fingerprint is not re-hashed here (``validate`` does that); everything else is checked.
    """
    require_valid(path)
    with open_dataset(path) as dataset:
        file = dataset.file
        first_session = next(iter(dataset.sessions))
        cameras = tuple(
            CameraSummary(
                name,
                camera.resolution[0],
                camera.resolution[1],
                str(file[f"sessions/{first_session}/images/{name}"].attrs.get("encoding", "raw")),
            )
            for name, camera in dataset.cameras.items()
        )
        views = []
        for name, view in dataset.views.items():
            present = sum(
                int(np.count_nonzero(file[f"sessions/{s}/clouds/{name}/present"][()])) for s in dataset.sessions
            )
            points = sum(int(file[f"sessions/{s}/clouds/{name}/points"].shape[0]) for s in dataset.sessions)
            views.append(
                ViewSummary(name, view.resolution[0], view.resolution[1], view.registration.method, present, points)
            )
        sessions = []
        for session_id, info in dataset.sessions.items():
            times = file[f"sessions/{session_id}/time_ns"]
            duration = (int(times[-1]) - int(times[0])) / 1e9 if times.shape[0] else 0.0
            sessions.append(
                SessionSummary(
                    session_id,
                    dataset.session_frame_count(session_id),
                    info.deformation,
                    info.operator,
                    info.date,
                    duration,
                    stored_bytes(file[f"sessions/{session_id}"]),
                )
            )
        by_group = {f"/{name}": stored_bytes(file[name]) for name in file}
        return DatasetSummary(
            path=str(path),
            name=dataset.name,
            schema_version=".".join(map(str, dataset.schema_version)),
            writer=str(dataset.attrs.get("writer", "")),
            created_utc=str(dataset.attrs.get("created_utc", "")),
            source_kind=str(dataset.attrs.get("source_kind", "")),
            fingerprint=dataset.fingerprint,
            body=dataset.body.name,
            body_size_mm=dataset.body.size_mm,
            prototype_points=len(dataset.body.prototype),
            cameras=cameras,
            views=tuple(views),
            sessions=tuple(sessions),
            frames=len(dataset),
            points=sum(view.points for view in views),
            file_bytes=Path(path).stat().st_size,
            stored_bytes_by_group=by_group,
        )


def human_bytes(count: int) -> str:
    size = float(count)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:.1f} TiB"


def summary_text(summary: DatasetSummary) -> str:
    """The human-readable form ``softprop-data info`` prints."""
    lines = [
        f"{summary.path}",
        f"  name            {summary.name}",
        f"  schema          softprop {summary.schema_version} (written by {summary.writer}, {summary.created_utc})",
        f"  source          {summary.source_kind}",
        f"  fingerprint     {summary.fingerprint}",
        f"  body            {summary.body}, size {summary.body_size_mm:g} mm, "
        f"prototype {summary.prototype_points} points",
        f"  cameras         {len(summary.cameras)} internal",
    ]
    lines += [f"    {camera.name:<14}{camera.width}x{camera.height} {camera.encoding}" for camera in summary.cameras]
    lines.append(f"  views           {len(summary.views)} external")
    lines += [
        f"    {view.name:<14}{view.width}x{view.height}, present in {view.frames_present} frames, "
        f"{view.points} points, registration {view.registration_method}"
        for view in summary.views
    ]
    lines.append(f"  sessions        {len(summary.sessions)}")
    lines += [
        f"    {session.id:<14}{session.frames} frames, {session.deformation}, {session.duration_s:.1f} s, "
        f"{human_bytes(session.stored_bytes)}"
        for session in summary.sessions
    ]
    lines.append(
        f"  totals          {summary.frames} frames, {summary.points} points, {human_bytes(summary.file_bytes)} on disk"
    )
    lines.append("  stored by group")
    lines += [f"    {group:<16}{human_bytes(size)}" for group, size in summary.stored_bytes_by_group.items()]
    return "\n".join(lines)
