"""``score``: a submission against a dataset's split part, with plain and occlusion-aware metrics.

Every number is recomputed here from the submitted clouds; nothing the submitter claims is
trusted. The output folder (``results.json``, ``per_frame.csv``, plots) is written whole or not
at all (``softprop_data.scoring.output``), so a refused submission leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics import DEFAULT_TAUS_MM, METRIC_VERSION, relative_error
from softprop_data.scheduler import Scheduler, parse_scheduler
from softprop_data.scoring.errors import SubmissionError
from softprop_data.scoring.inputs import ScoringHasher, frame_jobs, has_truth, session_of, session_poses
from softprop_data.scoring.labels import open_scored_dataset
from softprop_data.scoring.output import check_output, write_output
from softprop_data.scoring.results import (
    FLOOR_NOTE,
    NO_FLOOR_NOTE,
    ScoreConfig,
    ScoreResults,
    summarise_floor,
    summarise_rows,
)
from softprop_data.scoring.rows import FrameRow, frame_rows, limit_openmp
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionReader, open_submission
from softprop_data.splits import check_manifest, manifest_sha256, read_manifest

__all__ = ["ScoreResult", "score_submission"]


@dataclass(frozen=True)
class ScoreResult:
    output: Path
    scores: ScoreResults

    @property
    def results(self) -> dict[str, Any]:
        """``results.json``'s content, as a JSON object."""
        return self.scores.to_dict()


def _first(uids: Sequence[str]) -> str:
    return ", ".join(list(uids)[:10])


def _check_frames(submitted: list[str], expected: Sequence[str], where: str) -> None:
    seen: set[str] = set()
    duplicates = [uid for uid in submitted if uid in seen or seen.add(uid)]  # type: ignore[func-returns-value]
    if duplicates:
        raise SubmissionError(f"{where}: {len(duplicates)} duplicate frames, first: {_first(duplicates)}")
    missing = sorted(set(expected) - seen)
    extra = sorted(seen - set(expected))
    if missing:
        raise SubmissionError(f"{where}: {len(missing)} frames of the split part are missing, first: {_first(missing)}")
    if extra:
        raise SubmissionError(f"{where}: {len(extra)} frames are not in the split part, first: {_first(extra)}")


def _check_units(submission: SubmissionReader, view: str, body_size_mm: float, where: str) -> None:
    points = submission.cloud(view, 0)
    extent = float(np.max(np.ptp(points, axis=0)))
    # metres span about body/1000 and normalised units about 2; a poorly trained model's small blob must still score
    if extent < min(3.0, body_size_mm / 10.0):
        unit = "metres" if extent < 3.0 * body_size_mm / 1000.0 else "normalised [-1, 1] units"
        raise SubmissionError(
            f"{where}: /views/{view}: frame {submission.frame_uids[0]} spans {extent:.3g} across, but the body is "
            f"{body_size_mm:g} mm: the points look like {unit}; submit millimetres in the body frame"
        )


def _check_made_for(submission: SubmissionReader, dataset: SoftPropDataset, split_file: Path, split_sha: str) -> None:
    where = str(submission.path)
    if submission.info.dataset_fingerprint != dataset.fingerprint:
        raise SubmissionError(
            f"{where}: made for dataset {submission.info.dataset_fingerprint[:12]}…, "
            f"not {dataset.path} ({dataset.fingerprint[:12]}…)"
        )
    if submission.info.split_sha256 != split_sha:
        raise SubmissionError(
            f"{where}: made for split {submission.info.split_sha256[:12]}…, not {split_file} ({split_sha[:12]}…)"
        )


def _check_contents(submission: SubmissionReader, dataset: SoftPropDataset, expected: Sequence[str]) -> None:
    """Every frame of the part once and no other; a view per dataset view (or ``all``); millimetres."""
    where = str(submission.path)
    _check_frames(submission.frame_uids, expected, where)
    unknown = sorted(set(submission.views) - set(dataset.views) - {ALL_VIEWS})
    if unknown or (ALL_VIEWS not in submission.views and set(dataset.views) - set(submission.views)):
        raise SubmissionError(
            f"{where}: views {sorted(submission.views)}; give one per dataset view {list(dataset.views)} "
            "or one named 'all'"
        )
    for view in submission.views:
        _check_units(submission, view, dataset.body.size_mm, where)


def _check_whole_body(submission: SubmissionReader, dataset: SoftPropDataset, order: Sequence[str]) -> None:
    """A whole-body ``/views/all`` prediction needs every scored frame's pose where the sessions record poses."""
    if ALL_VIEWS not in submission.views:
        return
    locate = session_of(dataset)
    scored: dict[str, list[tuple[str, int]]] = {}
    for uid in order:
        session, local = locate(dataset.index_of(uid))
        scored.setdefault(session, []).append((uid, local))
    for session, frames in scored.items():
        poses = session_poses(dataset, session)
        if poses is not None:
            _refuse_invalid(submission, dataset, session, [uid for uid, local in frames if not poses[1][local]])


def _refuse_invalid(submission: SubmissionReader, dataset: SoftPropDataset, session: str, invalid: list[str]) -> None:
    if invalid:
        raise SubmissionError(
            f"{submission.path}: /views/all is a whole-body prediction, but {dataset.path}: "
            f"/sessions/{session}/pose/valid is false for {len(invalid)} scored frames (first: {_first(invalid)}): "
            "without the body's pose it cannot be placed in the views; submit one prediction per view"
        )


def _import_plotting() -> None:
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401


def warm_plotting() -> threading.Thread:
    """Import matplotlib on a background thread while scoring runs, so the plots cost only their drawing."""
    thread = threading.Thread(target=_import_plotting, name="softprop-import-matplotlib", daemon=True)
    thread.start()
    return thread


class _FileHash:
    """A file's sha256, read in chunks on a background thread (the read and the hash release the GIL)."""

    def __init__(self, path: Path) -> None:
        self._digest = ""
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(path,), name="softprop-sha256", daemon=True)
        self._thread.start()

    def _run(self, path: Path) -> None:
        try:
            digest = hashlib.sha256()
            with path.open("rb") as handle:
                while chunk := handle.read(1 << 22):
                    digest.update(chunk)
            self._digest = digest.hexdigest()
        except BaseException as error:  # re-raised by hexdigest() in the caller's thread
            self._error = error

    def hexdigest(self) -> str:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._digest


@limit_openmp()
def score_submission(
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    submission_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    part: str = "test",
    workers: int = 2,
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
    progress: Callable[[int], None] | None = None,
    labels: str | os.PathLike[str] | None = None,
    scheduler: str | Scheduler = "local",
) -> ScoreResult:
    """Score a submission on one part of a split; write results.json, per_frame.csv and plots to ``output``.

    With ``labels`` (a ``labels.h5`` from ``export-public``), ``dataset_path`` is the public file and the
    hidden clouds come from the labels: the results equal those against the full file. ``scheduler``
    (``local``, ``dask`` or ``dask://HOST:PORT``) says where the frames are scored; the results are the same.
    Scoring threads take whole frames, so OpenMP is limited to one thread each (``limit_openmp``).
    """
    chosen = parse_scheduler(scheduler)
    plotting = warm_plotting()
    split_file, submission_file, destination = Path(split_path), Path(submission_path), Path(output)
    check_output(
        destination, [Path(dataset_path), split_file, submission_file, None if labels is None else Path(labels)]
    )
    submission_hash = _FileHash(submission_file)
    manifest = read_manifest(split_file)
    split_sha = manifest_sha256(split_file)
    with open_scored_dataset(dataset_path, labels) as dataset, open_submission(submission_file) as submission:
        check_manifest(manifest, dataset, str(split_file))
        _check_made_for(submission, dataset, split_file, split_sha)
        expected = manifest.part(part).frame_uids
        _check_contents(submission, dataset, expected)
        order = sorted(expected)
        _check_whole_body(submission, dataset, order)
        truth = has_truth(dataset)
        hasher = ScoringHasher()
        rows: list[FrameRow]
        if chosen.kind == "local":
            rows = list(frame_rows(frame_jobs(dataset, submission, order, hasher=hasher), taus_mm, workers, progress))
        else:
            from softprop_data.scoring.distributed import score_rows

            rows = score_rows(dataset_path, submission_file, labels, order, taus_mm, chosen, workers, progress)
            for _ in frame_jobs(dataset, submission, order, hasher=hasher):  # the client reads once, to pin it
                pass
        body_size = dataset.body.size_mm
        info = submission.info
    metrics = summarise_rows(rows)
    floor = summarise_floor(rows, "as submitted", sum(row.floor_seconds for row in rows) / max(1, workers))
    plotting.join()
    results = ScoreResults(
        metrics=metrics,
        relative_error=relative_error(metrics["hausdorff_mm"].overall["mean"], body_size),
        metric_version=METRIC_VERSION,
        package_version=_package_version(),
        config=ScoreConfig(part, tuple(taus_mm), workers, str(chosen)),
        dataset_fingerprint=manifest.dataset_fingerprint,
        split_sha256=split_sha,
        submission_sha256=submission_hash.hexdigest(),
        method=info.method,
        runtime_ms_per_frame=info.runtime_ms_per_frame,
        hardware=info.hardware,
        frames=len(order),
        scored_frame_views=len(rows),
        floor=floor,
        floor_note=FLOOR_NOTE if floor is not None else NO_FLOOR_NOTE if not truth else "no view saw the truth surface",
        scoring_fingerprint=hasher.hexdigest(),
    )
    return ScoreResult(destination, write_output(destination, results, rows))


def _package_version() -> str:
    from softprop_data import __version__

    return __version__
