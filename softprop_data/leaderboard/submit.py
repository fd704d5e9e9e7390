"""``leaderboard submit`` and ``import``: score the predictions again, then store the row.

Nothing a submitter claims is trusted: every score comes from ``score_submission`` run here on
the submitted clouds. A submission already on the board (same sha256, dataset and split) is
found before scoring and reported, never stored twice.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from softprop_data.leaderboard.entries import Entry, read_entry_file
from softprop_data.leaderboard.errors import EntryError, LeaderboardError
from softprop_data.leaderboard.store import DEFAULT_STORE, AddResult, LeaderboardStore

__all__ = ["ImportSummary", "import_entries", "submit"]

PathLike = str | os.PathLike[str]


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _identity(dataset: PathLike, labels: PathLike | None) -> tuple[str, str]:
    """(dataset name, dataset fingerprint) of what the submission is scored against."""
    from softprop_data.scoring.labels import open_scored_dataset

    with open_scored_dataset(dataset, labels) as opened:
        return opened.name, opened.fingerprint


def submit(
    dataset: PathLike,
    split: PathLike,
    submission: PathLike,
    *,
    method: str,
    authors: str = "",
    description: str = "",
    labels: PathLike | None = None,
    store: PathLike = DEFAULT_STORE,
    part: str = "test",
    workers: int = 2,
    progress: Callable[[int], None] | None = None,
) -> AddResult:
    """Score ``submission`` on ``part`` of ``split`` and store the entry; report a duplicate instead."""
    from softprop_data.scoring.score import score_submission
    from softprop_data.splits import manifest_sha256, read_manifest

    if not method.strip():
        raise LeaderboardError(f"{submission}: the method name is empty; give --method NAME")
    submitted = _now()
    submission_path = Path(submission)
    if not submission_path.is_file():
        raise LeaderboardError(f"{submission_path}: no such submission file")
    manifest = read_manifest(split)
    dataset_name, fingerprint = _identity(dataset, labels)
    identity = (_sha256(submission_path), fingerprint, manifest_sha256(split))
    with LeaderboardStore(store) as board:
        found = board.find(identity)
        if found is not None:
            return AddResult(found[1], found[0], duplicate=True)
    with tempfile.TemporaryDirectory(prefix="softprop-leaderboard-") as scratch:
        scored = score_submission(
            dataset,
            split,
            submission,
            Path(scratch) / "scores",
            part=part,
            workers=workers,
            progress=progress,
            labels=labels,
        )
    scores = scored.scores
    entry = Entry(
        method=method.strip(),
        authors=authors.strip(),
        description=description.strip(),
        submission_sha256=scores.submission_sha256,
        dataset_name=dataset_name,
        dataset_fingerprint=scores.dataset_fingerprint,
        split_name=manifest.name,
        split_sha256=scores.split_sha256,
        part=part,
        metric_version=scores.metric_version,
        package_version=scores.package_version,
        hardware=scores.hardware or "",
        submitted_utc=submitted,
        scored_utc=_now(),
        runtime_ms_per_frame=scores.runtime_ms_per_frame,
        results=scores.to_dict(),
    )
    with LeaderboardStore(store) as board:
        return board.add(entry)


@dataclass(frozen=True)
class ImportSummary:
    added: int
    duplicates: int
    removed: int


def import_entries(folder: PathLike, *, store: PathLike = DEFAULT_STORE, replace: bool = False) -> ImportSummary:
    """Rebuild a store from published ``entries/*.json``; every file is read and checked before any is stored.

    ``replace`` deletes the store's entries first, so the store holds exactly the folder's.
    """
    directory = Path(folder)
    if not directory.is_dir():
        raise EntryError(f"{directory}: not a folder of entries; give the entries/ folder that render wrote")
    files = sorted(directory.glob("*.json"))
    if not files:
        raise EntryError(f"{directory}: holds no *.json entry; give the entries/ folder that render wrote")
    entries = [read_entry_file(path) for path in files]
    with LeaderboardStore(store) as board:
        removed = len(board.entries()) if replace else 0
        results = board.add_many(entries, replace=replace)
    duplicates = sum(result.duplicate for result in results)
    return ImportSummary(added=len(results) - duplicates, duplicates=duplicates, removed=removed)
