"""Planning a conversion: which recordings, under which mapping, become which sessions.

An export folder (one holding ``mapping.toml``) converts every session its mapping lists.
Otherwise each source is one recording, described by ``--mapping`` or by a ``mapping.toml``
beside it; its session comes from the mapping entry naming that recording, or is named after the
file. A lone legacy DeepSoRo folder, which carries no mapping, gets the default one. The
curator's options (session id, operator, deformation) are applied here, once.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from softprop_data._atomic import refuse_same_file
from softprop_data.capture.mapping import MAX_LENGTH_MM, MAX_POINTS, MAX_TOLERANCE_MS, CaptureMapping, SessionMapping
from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.converters.base import OnError, sha256_of_paths
from softprop_data.converters.deepsoro import default_mapping, is_deepsoro_folder
from softprop_data.converters.raw import RawPattern
from softprop_data.errors import ConversionError, UsageError
from softprop_data.records.dataset import NAME_PATTERN, SessionInfo

__all__ = [
    "MAPPING_FILE",
    "ConversionPlan",
    "ConvertOptions",
    "SessionPlan",
    "is_export_folder",
    "plan_conversion",
    "refuse_own_inputs",
]

MAPPING_FILE = "mapping.toml"


@dataclass(frozen=True)
class ConvertOptions:
    """Choices a curator makes on the command line; None keeps what the mapping says."""

    on_error: OnError = "fail"
    session_id: str | None = None
    operator: str | None = None
    deformation: Literal["free", "compliant"] | None = None
    body: str | None = None
    body_size_mm: float | None = None
    tolerance_ms: float | None = None
    image_encoding: Literal["raw", "png", "jpeg"] = "raw"
    raw_pattern: RawPattern | None = None  # how to read an ad-hoc folder of image files
    normalization: Literal["data", "mapping"] = "data"  # fit the [-1, 1] cube to the clouds, or keep the mapping's
    prototype_points: int = 2048  # where the body's prototype must be made from the first cloud

    def __post_init__(self) -> None:
        """Refuse values outside the documented ranges (those of the mapping, schemas/mapping-1.0.md)."""
        for name, value, high in (
            ("tolerance_ms", self.tolerance_ms, MAX_TOLERANCE_MS),
            ("body_size_mm", self.body_size_mm, MAX_LENGTH_MM),
        ):
            if value is not None and not 0 < value <= high:
                raise UsageError(f"{name} {value!r} is outside (0, {high:g}]; give a value in that range")
        if not 1 <= self.prototype_points <= MAX_POINTS:
            raise UsageError(
                f"prototype_points {self.prototype_points!r} is outside 1..{MAX_POINTS}; choose a count in that range"
            )


@dataclass(frozen=True)
class SessionPlan:
    """One recording to convert into one session: its mapping entry, and the session it is written as."""

    path: Path
    session: SessionMapping
    info: SessionInfo  # the mapping's entry with the options applied; the sync report joins its metadata


@dataclass(frozen=True)
class ConversionPlan:
    """The mapping, the folder its relative paths start from, and the sessions to convert in order."""

    mapping: CaptureMapping
    folder: Path
    sessions: tuple[SessionPlan, ...]
    mapping_file: Path  # hashed into the source hash where it exists

    def source_sha256(self, recording_hashes: Iterable[str] | None = None) -> str:
        """sha256 over the mapping file and every recording's hash, in session order.

        ``recording_hashes`` are those hashes where they were made elsewhere (by the tasks of a
        distributed conversion); by default each recording is hashed here.
        """
        if recording_hashes is None:
            recording_hashes = (sha256_of_paths([plan.path]) for plan in self.sessions)
        digest = hashlib.sha256()
        if self.mapping_file.is_file():
            digest.update(self.mapping_file.read_bytes())
        for recording in recording_hashes:
            digest.update(recording.encode("ascii"))
        return digest.hexdigest()

    def inputs(self) -> list[Path]:
        """What the conversion reads: the mapping file, each recording, the body's prototype and rest shape."""
        body = self.mapping.body
        shapes = [self.folder / name for name in (body.prototype, body.rest_shape) if name]
        return [self.mapping_file, *(session.path for session in self.sessions), *shapes]


def refuse_own_inputs(output: Path, sources: Sequence[Path], plan: ConversionPlan) -> None:
    """``SameFileError`` when writing ``output`` would replace a source, the mapping or a file of a recording.

    Only an output that exists can be an input, so the files of recording folders are looked at only then.
    """
    inputs = [*sources, *plan.inputs()]
    if output.exists() or output.is_symlink():
        folders = [session.path for session in plan.sessions if session.path.is_dir()]
        inputs += [file for folder in folders for file in folder.rglob("*")]
    refuse_same_file(output, inputs)


def is_export_folder(path: Path) -> bool:
    """A folder whose ``mapping.toml`` lists its sessions (what ``simulate`` and rig exports write)."""
    return (path / MAPPING_FILE).is_file()


def plan_conversion(
    sources: Sequence[Path], mapping_path: Path | None = None, options: ConvertOptions | None = None
) -> ConversionPlan:
    """The mapping and the sessions to convert, with ``options`` applied to each session."""
    options = options or ConvertOptions()
    if not sources:
        raise ConversionError("no source given; name a recording or an export folder")
    for source in sources:
        if not source.exists():
            raise ConversionError(f"{source}: no such file or folder; check the path")
    mapping, folder, entries = _recordings(sources, mapping_path)
    if options.session_id is not None and len(entries) != 1:
        raise ConversionError(f"--session-id names one session, but {len(entries)} recordings were given; drop it")
    single = len(entries) == 1
    sessions = tuple(
        SessionPlan(path, session, _session_info(path, session, options, single)) for path, session in entries
    )
    return ConversionPlan(mapping, folder, sessions, mapping_path or folder / MAPPING_FILE)


def _recordings(
    sources: Sequence[Path], mapping_path: Path | None
) -> tuple[CaptureMapping, Path, list[tuple[Path, SessionMapping]]]:
    """The mapping, its folder, and each recording with its mapping entry."""
    if mapping_path is None and len(sources) == 1 and is_export_folder(sources[0]):
        folder = sources[0]
        mapping = read_mapping(folder / MAPPING_FILE)
        return mapping, folder, [(folder / session.recording, session) for session in mapping.sessions]
    beside = {source.parent / MAPPING_FILE for source in sources if is_export_folder(source.parent)}
    if mapping_path is None and not beside and len(sources) == 1 and is_deepsoro_folder(sources[0]):
        legacy = sources[0]
        mapping = default_mapping(legacy, session=legacy.name if NAME_PATTERN.fullmatch(legacy.name) else "s01")
        return mapping, legacy, [(legacy, mapping.sessions[0])]
    if mapping_path is None:
        if len(beside) != 1:
            raise ConversionError(
                f"{sources[0]}: no mapping file; pass --mapping FILE (softprop-data convert --inspect {sources[0]} "
                "prints a starter one)"
            )
        mapping_path = beside.pop()
    mapping = read_mapping(mapping_path)
    by_recording = {(mapping_path.parent / session.recording).resolve(): session for session in mapping.sessions}
    entries = []
    for source in sources:
        session = by_recording.get(source.resolve())
        if session is None:
            default = mapping.sessions[0] if mapping.sessions else None
            session = SessionMapping(
                id=_session_id(source),
                recording=source.name,
                deformation=default.deformation if default else "free",
            )
        entries.append((source, session))
    return mapping, mapping_path.parent, entries


def _session_id(source: Path) -> str:
    """A session id from a recording's name: characters a session name may not hold become '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", source.stem or source.name).lstrip("_.-")[:64]
    return name if NAME_PATTERN.fullmatch(name) else "s01"


def _session_info(path: Path, session: SessionMapping, options: ConvertOptions, single: bool) -> SessionInfo:
    metadata = dict(session.metadata)
    if session.capture_metadata:
        metadata["capture"] = dict(session.capture_metadata)
    metadata["source"] = path.name
    return SessionInfo(
        id=(options.session_id if single and options.session_id else session.id),
        deformation=options.deformation or session.deformation,
        operator=options.operator if options.operator is not None else session.operator,
        date=session.date,
        notes=session.notes,
        metadata=metadata,
    )
