"""``score``: a submission against a dataset's split part, with plain and occlusion-aware metrics.

Every number is recomputed here from the submitted clouds; nothing the submitter claims is
trusted. The output folder (``results.json``, ``per_frame.csv``, plots) is written under a
temporary name and renamed at the end, so a refused submission leaves nothing behind.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data._atomic import temporary_sibling
from softprop_data.capture.transforms import invert_rigid
from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics import (
    DEFAULT_TAUS_MM,
    METRIC_VERSION,
    aggregate_rows,
    legacy_deepsoro,
    occluded_filter,
    relative_error,
    score_frames_parallel,
)
from softprop_data.scheduler import Scheduler, parse_scheduler
from softprop_data.scoring.labels import open_scored_dataset
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionError, SubmissionReader, open_submission
from softprop_data.splits import check_manifest, manifest_sha256, read_manifest

__all__ = ["ScoreResult", "score_submission"]

Echo = Callable[[str], None]
_CHUNK = 64  # frames scored together: bounded memory however long the split


@dataclass(frozen=True)
class ScoreResult:
    output: Path
    results: dict[str, Any]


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


def _jobs(dataset: SoftPropDataset, submission: SubmissionReader, order: Sequence[str]) -> Iterator[dict[str, Any]]:
    """One job per scored (frame, view): the prediction, the ground truth, what to filter it by."""
    position = {uid: index for index, uid in enumerate(submission.frame_uids)}
    for uid in order:
        index = dataset.index_of(uid)
        ref = dataset.frame_ref(index)
        pose = dataset.pose(index)
        world_body = np.asarray(pose.matrix) if pose is not None and pose.valid else np.eye(4)
        for view_name, view in dataset.views.items():
            cloud = dataset.view_cloud(view_name, index)
            if cloud is None:
                continue
            source = view_name if view_name in submission.views else ALL_VIEWS
            prediction = submission.cloud(source, position[uid])
            keep = None
            if cloud.visibility is not None:
                T_view_body = invert_rigid(np.asarray(view.extrinsics)) @ world_body
                keep = occluded_filter(prediction, T_view_body, np.asarray(view.intrinsics), cloud.visibility)
            yield {
                "frame_uid": uid,
                "session_id": ref.session,
                "view": view_name,
                "pred": prediction,
                "gt": cloud.points,
                "keep": keep,
            }


def _chunks(jobs: Iterator[dict[str, Any]]) -> Iterator[list[dict[str, Any]]]:
    chunk: list[dict[str, Any]] = []
    for job in jobs:
        chunk.append(job)
        if len(chunk) == _CHUNK:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _rows(
    jobs: Iterator[dict[str, Any]], taus: Sequence[float], workers: int, progress: Callable[[int], None] | None
) -> Iterator[dict[str, Any]]:
    for chunk in _chunks(jobs):
        plain = list(score_frames_parallel([(job["pred"], job["gt"]) for job in chunk], taus, workers))
        visible_jobs = [job for job in chunk if job["keep"] is not None and job["keep"].any()]
        visible = iter(
            score_frames_parallel([(job["pred"][job["keep"]], job["gt"]) for job in visible_jobs], taus, workers)
        )
        visible_ids = {id(job) for job in visible_jobs}
        for job, scores in zip(chunk, plain, strict=True):
            row: dict[str, Any] = {"frame_uid": job["frame_uid"], "session_id": job["session_id"], "view": job["view"]}
            row.update(scores.as_row())
            row["legacy_deepsoro"] = legacy_deepsoro(job["pred"], job["gt"])
            if id(job) in visible_ids:
                row.update({f"visible_{key}": value for key, value in next(visible).as_row().items()})
            yield row
            if progress is not None:
                progress(1)


def _plots(rows: list[dict[str, Any]], folder: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = [row["hausdorff_mm"] for row in rows]
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.hist(values, bins=40, color="#4477aa")
    axes.set_xlabel("symmetric Hausdorff distance per frame (mm)")
    axes.set_ylabel("frames")
    figure.tight_layout()
    figure.savefig(folder / "hausdorff_histogram.png", dpi=100)
    plt.close(figure)
    sessions = sorted({row["session_id"] for row in rows})
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.boxplot(
        [[row["hausdorff_mm"] for row in rows if row["session_id"] == s] for s in sessions], tick_labels=sessions
    )
    axes.set_xlabel("session")
    axes.set_ylabel("Hausdorff (mm)")
    figure.tight_layout()
    figure.savefig(folder / "hausdorff_by_session.png", dpi=100)
    plt.close(figure)
    return ["hausdorff_histogram.png", "hausdorff_by_session.png"]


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
    """
    chosen = parse_scheduler(scheduler)
    split_file, submission_file, destination = Path(split_path), Path(submission_path), Path(output)
    manifest = read_manifest(split_file)
    split_sha = manifest_sha256(split_file)
    with open_scored_dataset(dataset_path, labels) as dataset, open_submission(submission_file) as submission:
        check_manifest(manifest, dataset, str(split_file))
        where = str(submission_file)
        if submission.info.dataset_fingerprint != dataset.fingerprint:
            raise SubmissionError(
                f"{where}: made for dataset {submission.info.dataset_fingerprint[:12]}…, "
                f"not {dataset.path} ({dataset.fingerprint[:12]}…)"
            )
        if submission.info.split_sha256 != split_sha:
            raise SubmissionError(
                f"{where}: made for split {submission.info.split_sha256[:12]}…, not {split_file} ({split_sha[:12]}…)"
            )
        expected = manifest.part(part).frame_uids
        _check_frames(submission.frame_uids, expected, where)
        unknown = sorted(set(submission.views) - set(dataset.views) - {ALL_VIEWS})
        if unknown or (ALL_VIEWS not in submission.views and set(dataset.views) - set(submission.views)):
            raise SubmissionError(
                f"{where}: views {sorted(submission.views)}; give one per dataset view {list(dataset.views)} "
                "or one named 'all'"
            )
        for view in submission.views:
            _check_units(submission, view, dataset.body.size_mm, where)
        if chosen.kind == "local":
            rows = list(_rows(_jobs(dataset, submission, sorted(expected)), taus_mm, workers, progress))
        else:
            from softprop_data.scoring.distributed import score_rows

            order = sorted(expected)
            rows = score_rows(dataset_path, submission_file, labels, order, taus_mm, chosen, workers, progress)
        body_size = dataset.body.size_mm
        info = submission.info
    identity = ("frame_uid", "session_id", "view")
    keys = [key for key in rows[0] if key not in identity and not key.startswith("visible_")]
    summary = aggregate_rows(rows, keys)
    visible_rows = [row for row in rows if "visible_hausdorff_mm" in row]
    visible_keys = [key for key in (visible_rows[0] if visible_rows else {}) if key.startswith("visible_")]
    if visible_rows:
        summary.update(aggregate_rows(visible_rows, visible_keys))
    keys += visible_keys
    mean_hausdorff = summary["hausdorff_mm"]["overall"]["mean"]
    results: dict[str, Any] = {
        **{key: summary[key]["overall"] for key in keys},
        "relative_error": relative_error(mean_hausdorff, body_size),
        "by_session": {key: summary[key]["per_group"] for key in keys},
        "mean_over_sessions": {key: summary[key]["mean_over_sessions"] for key in keys},
        "legacy_note": (
            "legacy_deepsoro is the official DeepSoRo script's number (max squared pred-to-gt distance); "
            "never compare it with hausdorff_mm"
        ),
        "metric_version": METRIC_VERSION,
        "package_version": _package_version(),
        "config": {"part": part, "taus_mm": list(taus_mm), "workers": workers, "scheduler": str(chosen)},
        "dataset_fingerprint": manifest.dataset_fingerprint,
        "split_sha256": split_sha,
        "submission_sha256": hashlib.sha256(submission_file.read_bytes()).hexdigest(),
        "method": info.method,
        "runtime_ms_per_frame": info.runtime_ms_per_frame,
        "hardware": info.hardware,
        "frames": len(expected),
        "scored_frame_views": len(rows),
    }
    _write(destination, results, rows)
    return ScoreResult(destination, results)


def _package_version() -> str:
    from softprop_data import __version__

    return __version__


def _write(destination: Path, results: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    if destination.exists() and any(destination.iterdir()):
        raise SubmissionError(f"{destination}: exists and is not empty; choose a new output folder")
    temporary = temporary_sibling(destination)
    try:
        temporary.mkdir(parents=True)
        results["plots"] = _plots(rows, temporary)
        (temporary / "results.json").write_text(json.dumps(results, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        columns = list(dict.fromkeys(key for row in rows for key in row))
        with (temporary / "per_frame.csv").open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        if destination.exists():
            destination.rmdir()
        os.replace(temporary, destination)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
