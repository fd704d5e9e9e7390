"""One leaderboard entry: a scored submission, its provenance and its full ``results.json``.

An entry is published as one reviewable JSON file (``entries/<dataset>--<split>--<method>--<sha>.json``,
format ``softprop-leaderboard-entry``); ``leaderboard import`` reads those files back. An entry keeps
the metric version it was scored with: ``softprop-metrics/1.0`` entries are format 1.0.0
(``schemas/leaderboard-entry-1.0.json``), later ones format 1.1.0 (``-1.1.json``), which adds the
``scoring_fingerprint`` and the board's floor row (``board_floor``); see ``versions``. A reference row
(``reference``, set by ``leaderboard submit --reference`` or ``mark-reference``) or an entry with its viewer frames
(``viewer``, ``viewer_data``) is format 1.2.0 (``-1.2.json``); an entry with neither stays 1.1.0. Each
is checked against its own version's schema, a viewer's arrays beside it (``viewer_data.check_viewer``).
Published files are strict JSON: a NaN score is ``null``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from softprop_data.leaderboard.entry_schema import FILE_REMEDY, check_entry_document
from softprop_data.leaderboard.errors import EntryError
from softprop_data.leaderboard.versions import (
    ENTRY_VERSIONS,
    LEGACY_METRIC_VERSION,
    RESCORE,
    entry_version,
    is_legacy,
)
from softprop_data.leaderboard.viewer_data import check_viewer, viewer_summary
from softprop_data.textio import dumps_strict, load_json, to_strict_json

__all__ = [
    "ENTRY_FORMAT",
    "Entry",
    "EntryIdentity",
    "entry_file_name",
    "entry_summary",
    "entry_text",
    "read_entry_file",
]

ENTRY_FORMAT = "softprop-leaderboard-entry"
ENTRY_VERSION = "1.1.0"
"""The newest entry format; ``softprop-metrics/1.0`` entries are still written as 1.0.0."""
EntryIdentity = tuple[str, str, str, str, str]
"""(submission sha256, dataset fingerprint, split sha256, part, metric version)."""
TEXT_FIELDS = (
    "method",
    "authors",
    "description",
    "submission_sha256",
    "dataset_name",
    "dataset_fingerprint",
    "split_name",
    "split_sha256",
    "part",
    "metric_version",
    "package_version",
    "hardware",
    "submitted_utc",
    "scored_utc",
)
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


@dataclass(frozen=True)
class Entry:
    """One scored submission. ``results`` is the scorer's whole ``results.json``."""

    method: str
    authors: str
    description: str
    submission_sha256: str
    dataset_name: str
    dataset_fingerprint: str
    split_name: str
    split_sha256: str
    part: str
    metric_version: str
    package_version: str
    hardware: str
    submitted_utc: str
    scored_utc: str
    runtime_ms_per_frame: float | None
    results: Mapping[str, Any] = field(repr=False)
    scoring_fingerprint: str | None = None  # format 1.1: what score read, as results.json says
    board_floor: Mapping[str, Any] | None = field(default=None, repr=False)  # format 1.1: the board's floor row
    reference: bool = False  # format 1.2: a reference row (submit --reference, mark-reference), never by name
    viewer: Mapping[str, Any] | None = field(default=None, repr=False)  # format 1.2: the frames behind the numbers

    @property
    def version(self) -> str:
        """The entry format: 1.0.0 for 1.0 results; 1.2.0 for a reference row or one with its viewer; else 1.1.0."""
        return entry_version(self.metric_version, self.reference or self.viewer is not None)

    @property
    def identity(self) -> EntryIdentity:
        """What makes two entries the same: the submission's sha256, dataset, split, part and metric version.

        The same predictions scored under ``softprop-metrics/1.0`` and ``1.1`` are two entries, on two boards.
        """
        return (self.submission_sha256, self.dataset_fingerprint, self.split_sha256, self.part, self.metric_version)

    @property
    def board_key(self) -> tuple[str, str, str, str]:
        """The board the entry is on: (dataset fingerprint, split sha256, part, metric version)."""
        return (self.dataset_fingerprint, self.split_sha256, self.part, self.metric_version)

    @property
    def per_session(self) -> dict[str, Any]:
        """Per metric, each session's statistics."""
        return dict(self.results.get("by_session", {}))

    def to_dict(self) -> dict[str, Any]:
        document = {"format": ENTRY_FORMAT, "version": self.version, **asdict(self), "results": dict(self.results)}
        if is_legacy(self.metric_version):  # a 1.0 entry stays as it was published
            del document["scoring_fingerprint"], document["board_floor"]
        else:
            document["board_floor"] = None if self.board_floor is None else dict(self.board_floor)
        if self.version != "1.2.0":  # a 1.1 entry with neither stays as it was published
            del document["reference"], document["viewer"]
        else:
            document["viewer"] = None if self.viewer is None else dict(self.viewer)
        return document

    def checked(self, where: str, remedy: str = FILE_REMEDY) -> Entry:
        """This entry, once it passes the entry schema (NaN scores become None); ``where`` names it if not."""
        return Entry.from_dict(self.to_dict(), where, remedy)

    @classmethod
    def from_dict(cls, document: Any, where: str, remedy: str = FILE_REMEDY) -> Entry:
        """The entry in ``document``, once it passes the entry schema; ``where`` and ``remedy`` go into refusals."""
        if not isinstance(document, dict) or document.get("format") != ENTRY_FORMAT:
            raise EntryError(
                f"{where}: not a {ENTRY_FORMAT} file; publish entries with softprop-data leaderboard render"
            )
        version = _known_version(document.get("version"), where)
        _check_metric_version(document, version, where)
        document = to_strict_json(document)
        check_entry_document(document, where, remedy, version)
        _check_consistent(document, version, where, remedy)
        if document.get("viewer") is not None:
            check_viewer(document["viewer"], where)
        runtime = document["runtime_ms_per_frame"]
        return cls(
            **{name: document[name] for name in TEXT_FIELDS},
            runtime_ms_per_frame=None if runtime is None else float(runtime),
            results=document["results"],
            scoring_fingerprint=document.get("scoring_fingerprint"),
            board_floor=document.get("board_floor"),
            reference=bool(document.get("reference", False)),
            viewer=document.get("viewer"),
        )


def _known_version(version: Any, where: str) -> str:
    """The entry format version of the schema to check against: any 1.0.x reads as 1.0.0, 1.1.x as 1.1.0."""
    text = str(version)
    for known in ENTRY_VERSIONS:
        if text.split(".")[:2] == known.split(".")[:2] and len(text.split(".")) == 3:
            return known
    raise EntryError(
        f"{where}: entry format version {text[:20]!r} is not one this softprop-data reads "
        f"({', '.join(ENTRY_VERSIONS)}); upgrade softprop-data"
    )


def _results_version(document: Mapping[str, Any]) -> str | None:
    results = document.get("results")
    found = results.get("metric_version") if isinstance(results, Mapping) else None
    return found if isinstance(found, str) else None


def _check_metric_version(document: Mapping[str, Any], version: str, where: str) -> None:
    """A 1.1 entry needs 1.1 results (refused with what to do, before the schema); a 1.0 entry holds 1.0 only."""
    claimed = document.get("metric_version")
    results = document.get("results")
    legacy_results = _results_version(document) in (None, LEGACY_METRIC_VERSION) or (
        isinstance(results, Mapping) and "scoring_fingerprint" not in results
    )
    if version != "1.0.0" and (claimed == LEGACY_METRIC_VERSION or legacy_results):
        raise EntryError(
            f"{where}: a 1.1 entry needs softprop-metrics/1.1 results (with floor and scoring_fingerprint), "
            f"but its results are {_results_version(document) or 'softprop-metrics/1.0'}; {RESCORE}"
        )
    if version == "1.0.0" and isinstance(claimed, str) and not is_legacy(claimed):
        raise EntryError(
            f"{where}: entry format 1.0.0 holds softprop-metrics/1.0 results only, not {claimed[:40]!r}; "
            "write it again as format 1.1.0 (leaderboard render)"
        )


def _check_consistent(document: Mapping[str, Any], version: str, where: str, remedy: str) -> None:
    """The entry's metric version and scoring fingerprint are those of its results."""
    results = document["results"]
    pairs = [("metric_version", document["metric_version"], results.get("metric_version", document["metric_version"]))]
    if version != "1.0.0":
        pairs.append(("scoring_fingerprint", document["scoring_fingerprint"], results["scoring_fingerprint"]))
    for name, top, inner in pairs:
        if top != inner:
            raise EntryError(
                f"{where}: field {name}: {str(top)[:64]!r} is not the results' {str(inner)[:64]!r}; {remedy}"
            )


def _safe(text: str, limit: int = 40) -> str:
    return _UNSAFE.sub("-", text).strip("-.")[:limit] or "x"


def entry_file_name(entry: Entry) -> str:
    """A stable, file-system-safe name that sorts by dataset, split and method.

    A 1.0 entry of the test part keeps its published name; other parts and later metric versions
    add them, so the same predictions scored under two versions publish as two files.
    """
    parts = (entry.dataset_name, entry.split_name, entry.method)
    name = "--".join(_safe(part) for part in parts) + f"--{entry.submission_sha256[:12]}"
    if entry.part != "test":
        name += f"--{_safe(entry.part)}"
    if not is_legacy(entry.metric_version):
        name += f"--{_safe(entry.metric_version.removeprefix('softprop-'), 24)}"
    return name + ".json"


def entry_text(entry: Entry) -> str:
    """The canonical JSON of a published entry: sorted keys, so reviews show real changes only."""
    return dumps_strict(entry.to_dict(), indent=2, sort_keys=True) + "\n"


def entry_summary(entry: Entry) -> dict[str, Any]:
    """The entry as ``to_dict`` has it, its viewer's clouds left out (``viewer_summary``): for ``submit --json``."""
    document = entry.to_dict()
    if document.get("viewer") is not None:
        document["viewer"] = viewer_summary(document["viewer"])
    return document


def read_entry_file(path: Path) -> Entry:
    """The entry in ``path``, checked against the entry schema; size-limited, never a FIFO or device."""
    return Entry.from_dict(load_json(path, what="leaderboard entry", error=EntryError), str(path))
