"""``score``: a submission against a dataset's split part, with plain and occlusion-aware metrics.

Every number is recomputed here from the submitted clouds; nothing the submitter claims is
trusted. The output folder (``results.json``, ``per_frame.csv``, plots) is written whole or not
at all (``softprop_data.scoring.output``), so a refused submission leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics import DEFAULT_TAUS_MM, METRIC_VERSION, relative_error
from softprop_data.scheduler import Scheduler, parse_scheduler
from softprop_data.scoring.errors import SubmissionError
from softprop_data.scoring.labels import open_scored_dataset
from softprop_data.scoring.output import check_output, write_output
from softprop_data.scoring.results import ScoreConfig, ScoreResults, summarise_rows
from softprop_data.scoring.rows import FrameRow, frame_jobs, frame_rows, limit_openmp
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
    split_file, submission_file, destination = Path(split_path), Path(submission_path), Path(output)
    check_output(
        destination, [Path(dataset_path), split_file, submission_file, None if labels is None else Path(labels)]
    )
    manifest = read_manifest(split_file)
    split_sha = manifest_sha256(split_file)
    with open_scored_dataset(dataset_path, labels) as dataset, open_submission(submission_file) as submission:
        check_manifest(manifest, dataset, str(split_file))
        _check_made_for(submission, dataset, split_file, split_sha)
        expected = manifest.part(part).frame_uids
        _check_contents(submission, dataset, expected)
        order = sorted(expected)
        rows: list[FrameRow]
        if chosen.kind == "local":
            rows = list(frame_rows(frame_jobs(dataset, submission, order), taus_mm, workers, progress))
        else:
            from softprop_data.scoring.distributed import score_rows

            rows = score_rows(dataset_path, submission_file, labels, order, taus_mm, chosen, workers, progress)
        body_size = dataset.body.size_mm
        info = submission.info
    metrics = summarise_rows(rows)
    results = ScoreResults(
        metrics=metrics,
        relative_error=relative_error(metrics["hausdorff_mm"].overall["mean"], body_size),
        metric_version=METRIC_VERSION,
        package_version=_package_version(),
        config=ScoreConfig(part, tuple(taus_mm), workers, str(chosen)),
        dataset_fingerprint=manifest.dataset_fingerprint,
        split_sha256=split_sha,
        submission_sha256=hashlib.sha256(submission_file.read_bytes()).hexdigest(),
        method=info.method,
        runtime_ms_per_frame=info.runtime_ms_per_frame,
        hardware=info.hardware,
        frames=len(order),
        scored_frame_views=len(rows),
    )
    return ScoreResult(destination, write_output(destination, results, rows))


def _package_version() -> str:
    from softprop_data import __version__

    return __version__
