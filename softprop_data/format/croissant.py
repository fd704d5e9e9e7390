"""``card``: an MLCommons Croissant 1.0 JSON-LD description of a softprop file.

The card describes the one HDF5 file (a ``cr:FileObject`` with its sha256) and four record
sets: ``sessions`` (inline data, so any Croissant reader can list them), ``frames``, ``images``
and ``clouds`` (with the format 1.1 pixel classes where stored), and ``truth`` where the file
carries the noiseless truth surface (format 1.1), whose fields name their HDF5 datasets in
``source.extract.column``. In those paths ``*`` stands for each session id of ``/sessions@order``;
HDF5 is not a format Croissant readers load, so these record sets document the layout rather than make it loadable.

Licence, citation, url, description and version come, in this order, from what the caller
passes, from root attributes of those names (``license``, ``citation``, ``url``,
``description``, ``version``), or from the same keys where every session's metadata agrees.
``datePublished`` defaults to the file's ``created_utc`` date. Whatever their source, ``version``
must be semantic (MAJOR.MINOR.PATCH), ``datePublished`` ISO 8601, ``license`` an SPDX expression or
an http(s) URL and ``url`` an http(s) URL, so the card is one a Croissant validator accepts: a bad
value passed by the caller is a ``UsageError``, one stored in the file a ``DatasetError``.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from softprop_data._atomic import atomic_destination, check_output_folder, refuse_existing_file, refuse_same_file
from softprop_data.errors import DatasetError, UsageError
from softprop_data.format.hdf5 import attribute_text
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.textio import dumps_strict

__all__ = ["CONFORMS_TO", "CROISSANT_CONTEXT", "CardInfo", "CardResult", "dataset_card", "write_card"]

CONFORMS_TO = "http://mlcommons.org/croissant/1.0"
CROISSANT_CONTEXT: dict[str, Any] = {
    "@language": "en",
    "@vocab": "https://schema.org/",
    "citeAs": "cr:citeAs",
    "column": "cr:column",
    "conformsTo": "dct:conformsTo",
    "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/",
    "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"},
    "dct": "http://purl.org/dc/terms/",
    "equivalentProperty": "cr:equivalentProperty",
    "examples": {"@id": "cr:examples", "@type": "@json"},
    "extract": "cr:extract",
    "field": "cr:field",
    "fileProperty": "cr:fileProperty",
    "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet",
    "format": "cr:format",
    "includes": "cr:includes",
    "isLiveDataset": "cr:isLiveDataset",
    "jsonPath": "cr:jsonPath",
    "key": "cr:key",
    "md5": "cr:md5",
    "parentField": "cr:parentField",
    "path": "cr:path",
    "recordSet": "cr:recordSet",
    "references": "cr:references",
    "regex": "cr:regex",
    "repeated": "cr:repeated",
    "replace": "cr:replace",
    "samplingRate": "cr:samplingRate",
    "sc": "https://schema.org/",
    "separator": "cr:separator",
    "source": "cr:source",
    "subField": "cr:subField",
    "transform": "cr:transform",
}
"""The JSON-LD context of the Croissant 1.0 specification's example datasets, plus two terms
(``equivalentProperty``, ``samplingRate``) that mlcroissant's validator expects in a 1.0 context."""

HDF5_MEDIA_TYPE = "application/x-hdf5"
FILE_ID = "softprop-file"
_RECOMMENDED = ("license", "citeAs", "datePublished", "version")
_CHUNK = 1 << 20
_SEMVER = re.compile(
    r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)"
    r"(-[0-9A-Za-z-]+(\.[0-9A-Za-z-]+)*)?(\+[0-9A-Za-z-]+(\.[0-9A-Za-z-]+)*)?"
)
_SPDX_ID = re.compile(r"(LicenseRef-|DocumentRef-[0-9A-Za-z.-]+:LicenseRef-)?[0-9A-Za-z][0-9A-Za-z.+-]*")
_URL = re.compile(r"https?://[^\s\"'<>\\^`{|}]+")
_SPDX_OPERATORS = {"AND", "OR", "WITH"}


@dataclass(frozen=True)
class CardInfo:
    """What the file cannot know about itself; None takes it from the file's metadata (or leaves it out)."""

    name: str | None = None
    description: str | None = None
    url: str | None = None
    content_url: str | None = None
    license: str | None = None
    citation: str | None = None
    version: str | None = None
    date_published: str | None = None


@dataclass(frozen=True)
class CardResult:
    path: Path
    sha256: str
    missing: tuple[str, ...]  # Croissant's recommended properties the card had to leave out

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "sha256": self.sha256, "missing_recommended": list(self.missing)}


def write_card(
    dataset_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    info: CardInfo | None = None,
    *,
    progress: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> CardResult:
    """Write the Croissant card of ``dataset_path`` to ``output`` (JSON-LD), atomically.

    An existing ``output`` is refused (``OutputExistsError``) unless ``overwrite``; a folder, or the
    dataset itself (``SameFileError``), always is.
    """
    destination = Path(output)
    refuse_same_file(destination, [Path(dataset_path)], inside=False)
    refuse_existing_file(destination, overwrite)
    check_output_folder(destination)
    card = dataset_card(dataset_path, info, progress=progress)
    with atomic_destination(destination) as temporary:
        temporary.write_text(dumps_strict(card, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    missing = tuple(name for name in _RECOMMENDED if name not in card)
    return CardResult(destination, card["distribution"][0]["sha256"], missing)


def dataset_card(
    dataset_path: str | os.PathLike[str],
    info: CardInfo | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """The Croissant 1.0 JSON-LD document describing the softprop file at ``dataset_path``."""
    path = Path(dataset_path)
    given = info or CardInfo()
    check_card_info(given)
    with open_dataset(path) as dataset:
        metadata = _metadata(dataset, given)
        schema_version = attribute_text(dataset.file.attrs.get("schema_version", ""))
        record_sets = [_sessions(dataset), _frames(dataset), _images(dataset), _clouds(dataset)]
        if dataset.has_truth:
            record_sets.append(_truth(dataset))
    file_object = {
        "@type": "cr:FileObject",
        "@id": FILE_ID,
        "name": path.name,
        "description": f"The softprop HDF5 file (format softprop {schema_version}, schemas/README.md).",
        "contentUrl": given.content_url or path.name,
        "contentSize": f"{path.stat().st_size} B",
        "encodingFormat": HDF5_MEDIA_TYPE,
        "sha256": file_sha256(path, progress),
    }
    return {
        "@context": CROISSANT_CONTEXT,
        "@type": "sc:Dataset",
        "conformsTo": CONFORMS_TO,
        **metadata,
        "distribution": [file_object],
        "recordSet": record_sets,
    }


def file_sha256(path: Path, progress: Callable[[int], None] | None = None) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        while chunk := handle.read(_CHUNK):
            digest.update(chunk)
            if progress is not None:
                progress(len(chunk))
    return digest.hexdigest()


# -- dataset metadata ---------------------------------------------------------------------


def _stored(dataset: SoftPropDataset, key: str) -> str | None:
    """A root attribute, or a value every session's metadata agrees on."""
    if key in dataset.file.attrs:
        return attribute_text(dataset.file.attrs[key])
    values = {json.dumps(session.metadata.get(key)) for session in dataset.sessions.values()}
    if len(values) == 1:
        value = json.loads(values.pop())
        return None if value is None else str(value)
    return None


def _is_spdx_expression(text: str) -> bool:
    """An SPDX licence expression: ids joined by AND, OR or WITH, with balanced parentheses."""
    tokens = text.replace("(", " ( ").replace(")", " ) ").split()
    depth, expect_id = 0, True
    for token in tokens:
        if token == "(" and expect_id:
            depth += 1
        elif token == ")" and not expect_id and depth > 0:
            depth -= 1
        elif token in _SPDX_OPERATORS and not expect_id:
            expect_id = True
        elif expect_id and token not in _SPDX_OPERATORS and _SPDX_ID.fullmatch(token.removesuffix("+")):
            expect_id = False
        else:
            return False
    return bool(tokens) and depth == 0 and not expect_id


def _is_iso_date(text: str) -> bool:
    if not re.fullmatch(r"\d{4}-?\d{2}-?\d{2}([T ][0-9:.,+\-Z]+)?", text):
        return False
    try:
        datetime.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return False
    return True


_RULES: dict[str, tuple[str, Callable[[str], bool], str]] = {
    "version": ("--version", lambda text: _SEMVER.fullmatch(text) is not None, "MAJOR.MINOR.PATCH, e.g. 1.0.0"),
    "date_published": ("--date-published", _is_iso_date, "an ISO 8601 date, e.g. 2026-01-31"),
    "license": (
        "--license",
        lambda text: _is_spdx_expression(text) or _URL.fullmatch(text) is not None,
        "an SPDX licence id (e.g. CC-BY-4.0) or an http(s) URL",
    ),
    "url": ("--url", lambda text: _URL.fullmatch(text) is not None, "an http(s) URL"),
}


def check_card_info(info: CardInfo) -> None:
    """Raise ``UsageError`` for a caller's version, date, licence or url that a Croissant card cannot hold."""
    for key, (option, valid, wanted) in _RULES.items():
        value = getattr(info, key)
        if value is not None and not valid(value):
            raise UsageError(f"{option} {value!r} is not {wanted}; the card was not written")


def _checked_stored(dataset: SoftPropDataset, key: str, value: str | None) -> str | None:
    option, valid, wanted = _RULES[key]
    if value is not None and not valid(value):
        raise DatasetError(f"{dataset.path}: its {key} metadata {value!r} is not {wanted}; pass {option} to give one")
    return value


def _metadata(dataset: SoftPropDataset, given: CardInfo) -> dict[str, Any]:
    chosen = {field.name: getattr(given, field.name) for field in fields(CardInfo)}
    for key in ("description", "url", "license", "citation", "version"):
        chosen[key] = chosen[key] or _stored(dataset, key)
        if key in _RULES:
            chosen[key] = _checked_stored(dataset, key, chosen[key])
    created = attribute_text(dataset.file.attrs.get("created_utc", ""))
    document = {
        "name": chosen["name"] or dataset.name,
        "description": chosen["description"] or _description(dataset),
        "url": chosen["url"],
        "license": chosen["license"],
        "citeAs": chosen["citation"],
        "version": chosen["version"],
        "datePublished": chosen["date_published"] or (created[:10] if created else None),
        "keywords": ["soft robotics", "proprioception", "3D shape sensing", "point clouds", "DeepSoRo"],
    }
    return {key: value for key, value in document.items() if value}


def _description(dataset: SoftPropDataset) -> str:
    body = dataset.body
    source = attribute_text(dataset.file.attrs.get("source_kind", "unknown"))
    return (
        f"Soft-robot proprioception data in the softprop format: {_count(len(dataset), 'frame')} of the "
        f"{body.name} ({body.size_mm:g} mm) in {_count(len(dataset.sessions), 'session')}, each pairing "
        f"{_count(len(dataset.cameras), 'internal camera image')} with the partial point cloud seen by "
        f"{_count(len(dataset.views), 'outside depth view')}, in the body frame (mm); made from {source} data. "
        f"Content fingerprint {dataset.fingerprint}."
    )


def _count(number: int, thing: str) -> str:
    return f"{number:,} {thing}" + ("" if number == 1 else "s")


# -- record sets --------------------------------------------------------------------------


def _field(
    record_set: str, name: str, data_type: str, description: str, column: str | None = None, **extra: Any
) -> dict[str, Any]:
    field: dict[str, Any] = {
        "@type": "cr:Field",
        "@id": f"{record_set}/{name}",
        "name": name,
        "description": description,
        "dataType": data_type,
    }
    if column is not None:
        field["source"] = {"fileObject": {"@id": FILE_ID}, "extract": {"column": column}}
    field.update(extra)
    return field


def _record_set(name: str, description: str, field_list: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    return {
        "@type": "cr:RecordSet",
        "@id": name,
        "name": name,
        "description": description,
        "field": field_list,
        **extra,
    }


def _frame_uid_field(record_set: str) -> dict[str, Any]:
    return _field(
        record_set,
        "frame_uid",
        "sc:Text",
        "The frame: '<session>/<index:06d>'.",
        "/sessions/*/frame_uid",
        references={"field": {"@id": "frames/frame_uid"}},
    )


def _sessions(dataset: SoftPropDataset) -> dict[str, Any]:
    rows = [
        {
            "sessions/id": session.id,
            "sessions/deformation": session.deformation,
            "sessions/operator": session.operator,
            "sessions/date": session.date,
            "sessions/frames": dataset.session_frame_count(session.id),
        }
        for session in dataset.sessions.values()
    ]
    field_list = [
        _field("sessions", "id", "sc:Text", "Session id (/sessions@order): the '*' in the other record sets' paths."),
        _field("sessions", "deformation", "sc:Text", "free or compliant (/sessions/*@deformation)."),
        _field("sessions", "operator", "sc:Text", "Who deformed the body (/sessions/*@operator)."),
        _field("sessions", "date", "sc:Text", "Recording date, ISO 8601 (/sessions/*@date)."),
        _field("sessions", "frames", "sc:Integer", "Frames in the session: the length of /sessions/*/time_ns."),
    ]
    return _record_set(
        "sessions",
        "Recording sessions, in /sessions@order, each with its own operator.",
        field_list,
        key={"@id": "sessions/id"},
        data=rows,
    )


def _frames(dataset: SoftPropDataset) -> dict[str, Any]:
    field_list = [
        _field("frames", "frame_uid", "sc:Text", "The frame's uid: '<session>/<index:06d>'.", "/sessions/*/frame_uid"),
        _field(
            "frames",
            "session_id",
            "sc:Text",
            "The session the frame belongs to.",
            "/sessions/*/frame_uid",
            references={"field": {"@id": "sessions/id"}},
        ),
        _field("frames", "time_ns", "sc:Integer", "Capture time, ns since the Unix epoch.", "/sessions/*/time_ns"),
    ]
    field_list[1]["source"]["transform"] = {"regex": "^([^/]+)/"}
    if any("pose" in dataset.file[f"/sessions/{session}"] for session in dataset.sessions):
        field_list.append(
            _field(
                "frames",
                "body_pose",
                "sc:Float",
                "T_world_body, a 4x4 matrix per frame (mm), where the session stores body poses.",
                "/sessions/*/pose/matrix",
            )
        )
    return _record_set(
        "frames", f"One record per frame ({len(dataset):,} frames).", field_list, key={"@id": "frames/frame_uid"}
    )


def _images(dataset: SoftPropDataset) -> dict[str, Any]:
    field_list = [_frame_uid_field("images")]
    for name, camera in dataset.cameras.items():
        width, height = camera.resolution
        encoding = _image_encoding(dataset, name)
        layout = "(F, H, W, 3) uint8 RGB pixels" if encoding == "raw" else f"one {encoding} byte string per frame"
        field_list.append(
            _field(
                "images",
                name,
                "sc:ImageObject",
                f"Internal camera {name}, {width}x{height} px, {layout}.",
                f"/sessions/*/images/{name}",
            )
        )
    return _record_set(
        "images", "The internal camera images of each frame, one field per camera in stacking order.", field_list
    )


def _image_encoding(dataset: SoftPropDataset, camera: str) -> str:
    for session in dataset.sessions:
        node = dataset.file.get(f"/sessions/{session}/images/{camera}")
        if node is not None:
            return attribute_text(node.attrs.get("encoding", "raw"))
    return "raw"


def _stored_in_any(dataset: SoftPropDataset, relative: str) -> bool:
    return any(f"/sessions/{session}/{relative}" in dataset.file for session in dataset.sessions)


def _clouds(dataset: SoftPropDataset) -> dict[str, Any]:
    field_list = [_frame_uid_field("clouds")]
    for view in dataset.views:
        base = f"/sessions/*/clouds/{view}"
        field_list.extend(_view_fields(dataset, view, base))
    return _record_set(
        "clouds",
        "The outside views' partial ground-truth clouds of each frame, in the body frame (mm); frame i of a "
        "session is points[offsets[i]:offsets[i + 1]] where present[i].",
        field_list,
    )


def _view_fields(dataset: SoftPropDataset, view: str, base: str) -> Iterator[dict[str, Any]]:
    width, height = dataset.views[view].resolution
    yield _field(
        "clouds", f"{view}/points", "sc:Float", f"{view}: (P, 3) float32 points, mm, body frame.", base + "/points"
    )
    yield _field("clouds", f"{view}/offsets", "sc:Integer", f"{view}: (F + 1,) int64 row offsets.", base + "/offsets")
    yield _field(
        "clouds", f"{view}/present", "sc:Boolean", f"{view}: (F,) whether the view saw the frame.", base + "/present"
    )
    if _stored_in_any(dataset, f"clouds/{view}/colors"):
        yield _field("clouds", f"{view}/colors", "sc:Integer", f"{view}: (P, 3) uint8 RGB per point.", base + "/colors")
    if _stored_in_any(dataset, f"clouds/{view}/visibility"):
        yield _field(
            "clouds",
            f"{view}/visibility",
            "sc:Boolean",
            f"{view}: (F, {height}, {width}) mask of the depth pixels that saw the body.",
            base + "/visibility",
        )
    if _stored_in_any(dataset, f"clouds/{view}/pixel_class"):
        yield _field(
            "clouds",
            f"{view}/pixel_class",
            "sc:Integer",
            f"{view}: (F, {height}, {width}) uint8 class of each depth pixel: 0 background, 1 body, 2 occluder "
            "(in front of the body), 3 unknown; 0 where the view is absent (format 1.1, schemas/README.md).",
            base + "/pixel_class",
        )


def _truth(dataset: SoftPropDataset) -> dict[str, Any]:
    count = 0 if dataset.body.rest_shape is None else len(dataset.body.rest_shape)
    field_list = [
        _frame_uid_field("truth"),
        _field(
            "truth",
            "vertices",
            "sc:Float",
            f"(F, {count}, 3) float32 mm, body frame: the vertices of /body/rest_shape deformed in each frame, "
            "triangles /body/rest_faces; 0 where present is false.",
            "/sessions/*/truth/vertices",
        ),
        _field(
            "truth",
            "present",
            "sc:Boolean",
            "(F,) whether the frame's truth is in the file (false where it is held out with the test labels).",
            "/sessions/*/truth/present",
        ),
    ]
    return _record_set(
        "truth",
        "The noiseless deformed body surface of each frame (format 1.1), in the sessions that store it; "
        "not part of the content fingerprint.",
        field_list,
    )
