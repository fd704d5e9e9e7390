"""One leaderboard entry: a scored submission, its provenance and its full ``results.json``.

An entry is published as one reviewable JSON file (``entries/<dataset>--<split>--<method>--<sha>.json``,
format ``softprop-leaderboard-entry``, checked against ``schemas/leaderboard-entry-1.0.json``);
``leaderboard import`` reads those files back. Published files are strict JSON: a NaN score is ``null``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from softprop_data.leaderboard.entry_schema import FILE_REMEDY, check_entry_document
from softprop_data.leaderboard.errors import EntryError
from softprop_data.textio import dumps_strict, load_json, to_strict_json

__all__ = ["ENTRY_FORMAT", "Entry", "entry_file_name", "entry_text", "read_entry_file"]

ENTRY_FORMAT = "softprop-leaderboard-entry"
ENTRY_VERSION = "1.0.0"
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

    @property
    def identity(self) -> tuple[str, str, str]:
        """What makes two entries the same submission: its sha256, the dataset and the split."""
        return (self.submission_sha256, self.dataset_fingerprint, self.split_sha256)

    @property
    def per_session(self) -> dict[str, Any]:
        """Per metric, each session's statistics."""
        return dict(self.results.get("by_session", {}))

    def to_dict(self) -> dict[str, Any]:
        return {"format": ENTRY_FORMAT, "version": ENTRY_VERSION, **asdict(self), "results": dict(self.results)}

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
        if str(document.get("version", "")).split(".")[0] != ENTRY_VERSION.split(".")[0]:
            raise EntryError(
                f"{where}: entry format version {document.get('version')!r} is not {ENTRY_VERSION}; "
                "upgrade softprop-data"
            )
        document = to_strict_json(document)
        check_entry_document(document, where, remedy)
        runtime = document["runtime_ms_per_frame"]
        return cls(
            **{name: document[name] for name in TEXT_FIELDS},
            runtime_ms_per_frame=None if runtime is None else float(runtime),
            results=document["results"],
        )


def _safe(text: str, limit: int = 40) -> str:
    return _UNSAFE.sub("-", text).strip("-.")[:limit] or "x"


def entry_file_name(entry: Entry) -> str:
    """A stable, file-system-safe name that sorts by dataset, split and method."""
    parts = (entry.dataset_name, entry.split_name, entry.method)
    return "--".join(_safe(part) for part in parts) + f"--{entry.submission_sha256[:12]}.json"


def entry_text(entry: Entry) -> str:
    """The canonical JSON of a published entry: sorted keys, so reviews show real changes only."""
    return dumps_strict(entry.to_dict(), indent=2, sort_keys=True) + "\n"


def read_entry_file(path: Path) -> Entry:
    """The entry in ``path``, checked against the entry schema; size-limited, never a FIFO or device."""
    return Entry.from_dict(load_json(path, what="leaderboard entry", error=EntryError), str(path))
