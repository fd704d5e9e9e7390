"""Writing a mapping file: ``mapping_text`` (the TOML text) and ``write_mapping`` (atomically, to a path)."""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import tomli_w

from softprop_data._atomic import atomic_destination
from softprop_data.capture.mapping import CaptureMapping, Matrix, ProcessingMapping
from softprop_data.errors import SchemaError
from softprop_data.textio import dumps_attribute_json

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["mapping_text", "write_mapping"]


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


def _json_text(metadata: Mapping[str, Any], where: str, key: str) -> str:
    """Metadata as the strict JSON string a mapping stores (and the dataset's attribute will hold)."""
    return dumps_attribute_json(dict(metadata), where=f"{where}: key '{key}'", error=SchemaError)


def _to_toml(mapping: CaptureMapping, where: str) -> dict[str, Any]:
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
                "rig_metadata": _json_text(source.rig_metadata, where, "source.rig_metadata"),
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
                "metadata": _json_text(session.metadata, where, f"sessions.{session.id}.metadata"),
                "capture_metadata": _json_text(
                    session.capture_metadata, where, f"sessions.{session.id}.capture_metadata"
                ),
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
        document = _to_toml(mapping, where)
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
    with atomic_destination(Path(path)) as temporary:
        temporary.write_text(text, encoding="utf-8")
