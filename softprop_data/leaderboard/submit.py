"""``leaderboard submit`` and ``import``: score the predictions again, then store the row.

Nothing a submitter claims is trusted: every score comes from ``score_submission`` run here on
the submitted clouds. A submission already on the board (same sha256, dataset, split, part and
metric version) is found before scoring and reported, never stored twice. A trained model's
predictions are accepted on the boards of its training identity (or, for submissions that record
only the split they trained on, on that split's board).

On a board whose dataset carries noiseless truth (its results have a ``floor``), the first entry's
submit also scores the oracle at 10,000 points (``scoring.score_floor``); that floor row is stored
with the entry (``Entry.board_floor``) and every later entry of the board carries the same row.

Every new 1.1 entry also stores its viewer frames (``frames.viewer_frames``: the three worst test
frames and the median one by per-frame ``hausdorff_mm``, their clouds downsampled), and
``reference=True`` (``--reference``, which ``scripts/reference-entries`` passes) marks it a reference row.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softprop_data.leaderboard.entries import Entry, EntryIdentity, read_entry_file
from softprop_data.leaderboard.errors import EntryError, LeaderboardError
from softprop_data.leaderboard.ranking import board_floor
from softprop_data.leaderboard.store import DEFAULT_STORE, AddResult, LeaderboardStore
from softprop_data.leaderboard.versions import FLOOR_POINTS, RESCORE, is_legacy

if TYPE_CHECKING:
    from softprop_data.scoring.results import ScoreResults
    from softprop_data.splits import SplitManifest

__all__ = ["ImportSummary", "import_entries", "submit"]

PathLike = str | os.PathLike[str]


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _metric_version() -> str:
    """The metric version ``score`` scores with now: a submission's entry under it is found before scoring."""
    from softprop_data.metrics import METRIC_VERSION

    return METRIC_VERSION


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


def _check_training_split(submission: Path, split: Path, split_sha: str, manifest: SplitManifest) -> None:
    """A model trained on another split may have learnt this board's test frames: refuse its predictions.

    A submission's ``training_identity`` (submission 1.1) decides where it is given: every board whose
    split has the same training identity (the same dataset, train and val parts, as a v3 preset's two
    boards) accepts it, any other refuses it. Without one, ``training_split_sha256`` must be this
    board's split; a submission that records neither is accepted (a method that learns nothing).
    """
    from softprop_data.scoring.submission import open_submission
    from softprop_data.splits import training_identity

    with open_submission(submission) as opened:
        trained_on, identity = opened.training_split_sha256, opened.training_identity
    if identity is not None:
        board = training_identity(manifest)
        if identity != board:
            raise LeaderboardError(
                f"{submission}: the model's training identity is {identity}, not {board}, that of this board's "
                f"split {split}: it learnt from other train or val frames and may have seen the test frames; "
                f"train on {split} (or a board of the same training identity) and predict again"
            )
        return
    if trained_on is not None and trained_on != split_sha:
        raise LeaderboardError(
            f"{submission}: the model was trained on the split {trained_on[:12]}…, not this board's split "
            f"{split} ({split_sha[:12]}…), so it may have seen the test frames; train on {split} and predict again"
        )


def _has_store(store: PathLike) -> bool:
    path = Path(store)
    return path.exists() and not (path.is_file() and path.stat().st_size == 0)  # none yet, or another submit makes it


def _find(store: PathLike, identity: EntryIdentity) -> AddResult | None:
    """The entry already on the board for this submission, dataset and split; a missing store has none."""
    if not _has_store(store):
        return None
    with LeaderboardStore(store, read_only=True) as board:
        found = board.find(identity)
    return None if found is None else AddResult(found[1], found[0], duplicate=True)


def _stored_floor(store: PathLike, key: tuple[str, str, str, str]) -> Mapping[str, Any] | None:
    """The floor row already stored on the board ``key``, if any."""
    if not _has_store(store):
        return None
    with LeaderboardStore(store, read_only=True) as board:
        return board_floor(board.board(key))


def _score_floor(dataset: PathLike, split: PathLike, part: str, labels: PathLike | None) -> Mapping[str, Any]:
    """The board's floor row: the oracle at ``FLOOR_POINTS`` points per frame and view (results.json's shape)."""
    from softprop_data.scoring.floor import score_floor

    return score_floor(dataset, split, part=part, points=FLOOR_POINTS, labels=labels).to_dict()


def _with_floor(
    entry: Entry, store: PathLike, dataset: PathLike, split: PathLike, labels: PathLike | None, where: Path
) -> Entry:
    """A 1.1 entry with its scoring fingerprint and the board's floor row (computed here if the board has none)."""
    if is_legacy(entry.metric_version):
        return entry
    fingerprint = entry.results.get("scoring_fingerprint")
    if not isinstance(fingerprint, str) or "floor" not in entry.results:
        raise LeaderboardError(
            f"{where}: the scorer gave {entry.metric_version} results without a scoring_fingerprint or floor, "
            f"which a 1.1 entry needs; {RESCORE}"
        )
    floor = None
    if entry.results["floor"] is not None:  # the dataset carries noiseless truth: the board has a floor row
        floor = _stored_floor(store, entry.board_key) or _score_floor(dataset, split, entry.part, labels)
    return dataclasses.replace(entry, scoring_fingerprint=fingerprint, board_floor=floor)


def _entry(
    scores: ScoreResults,
    split_name: str,
    part: str,
    method: str,
    authors: str,
    description: str,
    dataset_name: str,
    submitted: str,
) -> Entry:
    return Entry(
        method=method.strip(),
        authors=authors.strip(),
        description=description.strip(),
        submission_sha256=scores.submission_sha256,
        dataset_name=dataset_name,
        dataset_fingerprint=scores.dataset_fingerprint,
        split_name=split_name,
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
    reference: bool = False,
) -> AddResult:
    """Score ``submission`` on ``part`` of ``split`` and store the entry with its viewer frames; report a duplicate.

    ``reference`` marks the entry a reference row (the maintainers' baselines), whatever its method is called.
    """
    from softprop_data.leaderboard.frames import viewer_frames
    from softprop_data.scoring.score import score_submission
    from softprop_data.splits import manifest_sha256, read_manifest

    if not method.strip():
        raise LeaderboardError(f"{submission}: the method name is empty; give --method NAME")
    submitted = _now()
    submission_path = Path(submission)
    if not submission_path.is_file():
        raise LeaderboardError(f"{submission_path}: no such submission file")
    manifest = read_manifest(split)
    split_sha = manifest_sha256(split)
    _check_training_split(submission_path, Path(split), split_sha, manifest)
    dataset_name, fingerprint = _identity(dataset, labels)
    found = _find(store, (_sha256(submission_path), fingerprint, split_sha, part, _metric_version()))
    if found is not None:
        return found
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
        viewer = None
        if not is_legacy(scored.scores.metric_version):
            per_frame = Path(scratch) / "scores" / "per_frame.csv"
            viewer = viewer_frames(dataset, submission_path, labels, per_frame, f"{submission}: its viewer frames")
    entry = _entry(scored.scores, manifest.name, part, method, authors, description, dataset_name, submitted)
    entry = dataclasses.replace(entry, reference=reference, viewer=viewer)
    entry = _with_floor(entry, store, dataset, split, labels, submission_path)
    entry = entry.checked(f"{submission}: its entry", "shorten the --method, --authors, --description or hardware text")
    with LeaderboardStore(store) as board:  # made only now: a submission refused above leaves no store behind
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
