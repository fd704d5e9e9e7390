"""The per-frame path of scoring, shared by a local run and Dask tasks: jobs, chunks of them, rows of scores.

A job is one scored (frame, view): the prediction, the ground truth and the occlusion filter. Jobs
are scored in chunks of ``CHUNK`` (bounded memory however long the split); each gives one row: the
plain metrics, the legacy number, and the same metrics on the visible points where the view has a mask.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.capture.transforms import invert_rigid
from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics import legacy_deepsoro, occluded_filter, score_frames_parallel
from softprop_data.records.dataset import FloatArray
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionReader

__all__ = [
    "CHUNK",
    "VISIBLE",
    "FrameRow",
    "ScoreJob",
    "frame_jobs",
    "frame_rows",
    "job_chunks",
    "limit_openmp",
]

CHUNK = 64  # frames scored together
VISIBLE = "visible_"  # prefix of the occlusion-aware columns


@dataclass(frozen=True)
class ScoreJob:
    """One scored (frame, view): what was predicted, the ground truth, and which predicted points are visible."""

    frame_uid: str
    session_id: str
    view: str
    pred: FloatArray  # mm, body frame
    gt: FloatArray
    keep: npt.NDArray[np.bool_] | None = None  # None: the view has no occlusion mask


@dataclass(frozen=True)
class FrameRow:
    """The scores of one job, as one line of ``per_frame.csv``."""

    frame_uid: str
    session_id: str
    view: str
    scores: dict[str, float]  # the plain metrics, then legacy_deepsoro
    visible: dict[str, float] | None = None  # the plain metrics on the visible points only

    def columns(self) -> dict[str, str | float]:
        """The CSV row: identity, plain metrics, legacy number, then the ``visible_`` metrics."""
        row: dict[str, str | float] = {"frame_uid": self.frame_uid, "session_id": self.session_id, "view": self.view}
        row.update(self.scores)
        if self.visible is not None:
            row.update({f"{VISIBLE}{key}": value for key, value in self.visible.items()})
        return row


@contextlib.contextmanager
def limit_openmp() -> Iterator[None]:
    """One OpenMP thread per scoring thread while scoring runs, unless ``OMP_NUM_THREADS`` was set.

    Whole frames go to each thread, so pykdtree's own team would only oversubscribe the cores. The
    variable reaches the Dask worker processes started meanwhile (local threads are capped one by one
    as they start); it is removed again afterwards, so that torch, imported later in the same process
    (the demo trains after scoring), still gets every core. Usable as a decorator.
    """
    if "OMP_NUM_THREADS" in os.environ:
        yield
        return
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        os.environ.pop("OMP_NUM_THREADS", None)


def frame_jobs(dataset: SoftPropDataset, submission: SubmissionReader, order: Sequence[str]) -> Iterator[ScoreJob]:
    """One job per scored (frame, view), frames in ``order``: the prediction, the ground truth, what to filter it by."""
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
            yield ScoreJob(uid, ref.session, view_name, prediction, cloud.points, keep)


def job_chunks(jobs: Iterable[ScoreJob], size: int = CHUNK) -> Iterator[list[ScoreJob]]:
    chunk: list[ScoreJob] = []
    for job in jobs:
        chunk.append(job)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def frame_rows(
    jobs: Iterable[ScoreJob], taus: Sequence[float], workers: int, progress: Callable[[int], None] | None = None
) -> Iterator[FrameRow]:
    """The row of each job, in the jobs' order, scored on ``workers`` threads."""
    for chunk in job_chunks(jobs):
        plain = list(score_frames_parallel([(job.pred, job.gt) for job in chunk], taus, workers))
        visible_jobs = [job for job in chunk if job.keep is not None and job.keep.any()]
        visible = iter(score_frames_parallel([(job.pred[job.keep], job.gt) for job in visible_jobs], taus, workers))
        visible_ids = {id(job) for job in visible_jobs}
        for job, scores in zip(chunk, plain, strict=True):
            columns = {**scores.as_row(), "legacy_deepsoro": legacy_deepsoro(job.pred, job.gt)}
            masked = next(visible).as_row() if id(job) in visible_ids else None
            yield FrameRow(job.frame_uid, job.session_id, job.view, columns, masked)
            if progress is not None:
                progress(1)
