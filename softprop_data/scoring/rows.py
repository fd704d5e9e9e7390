"""The per-frame path of scoring, shared by a local run and Dask tasks: jobs and rows of scores.

A job is one scored (frame, view): the prediction, the ground truth, where the view saw the body from
(``ViewGeometry``: body-to-view transform, intrinsics, pixel classes) and, where the dataset carries
the noiseless truth, the surface to sample the floor from. A worker thread scores a whole job in one
pass (``metrics.score_view``: both distance arrays, visibility, every metric, the floor); the main
thread only reads arrays in bulk and hands them out (``scoring.inputs``). Each job gives one row.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

from softprop_data.metrics import VISIBLE, KDTree, MetricError, Surface, ViewGeometry, floor_scores, score_view
from softprop_data.metrics.distances import as_cloud, limit_openmp_this_thread
from softprop_data.records.dataset import FloatArray

__all__ = ["CHUNK", "FLOOR", "VISIBLE", "FrameRow", "ScoreJob", "floor_row", "frame_rows", "limit_openmp", "score_job"]

CHUNK = 64  # jobs in flight per worker thread at most (bounded memory however long the split)
FLOOR = "floor_"  # prefix of the floor's columns in per_frame.csv


@dataclass(frozen=True)
class ScoreJob:
    """One scored (frame, view): what was predicted, the ground truth, the view's geometry, the truth surface."""

    frame_uid: str
    session_id: str
    view: str
    pred: FloatArray  # mm, body frame
    gt: FloatArray
    geometry: ViewGeometry | None = None  # None: no known pose for the frame (no visible scores)
    surface: Surface | None = None  # None: no noiseless truth (no floor)


@dataclass(frozen=True)
class FrameRow:
    """The scores of one job, as one line of ``per_frame.csv``."""

    frame_uid: str
    session_id: str
    view: str
    scores: dict[str, float]  # the plain metrics, then legacy_deepsoro_m2
    visible: dict[str, float] | None = None  # the metrics under the visible protocol (no legacy)
    floor: dict[str, float] | None = None  # the oracle's plain and visible_ columns
    floor_seconds: float = 0.0  # thread time spent on the floor (not a column)

    def columns(self) -> dict[str, str | float]:
        """The CSV row: identity, plain metrics, legacy number, the ``visible_`` metrics, then ``floor_...``."""
        row: dict[str, str | float] = {"frame_uid": self.frame_uid, "session_id": self.session_id, "view": self.view}
        row.update(self.scores)
        if self.visible is not None:
            row.update({f"{VISIBLE}{key}": value for key, value in self.visible.items()})
        if self.floor is not None:
            row.update({f"{FLOOR}{key}": value for key, value in self.floor.items()})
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


def score_job(job: ScoreJob, taus: Sequence[float]) -> FrameRow:
    """The row of one job: every column from one pass (``metrics.score_view``)."""
    if len(job.pred) == 0:  # a floor-only job (score_floor): no prediction, the oracle alone
        return floor_row(job, taus)
    scores = score_view(job.pred, job.gt, job.geometry, taus, job.surface)
    return FrameRow(
        job.frame_uid, job.session_id, job.view, scores.plain, scores.visible, scores.floor, scores.floor_seconds
    )


def floor_row(job: ScoreJob, taus: Sequence[float]) -> FrameRow:
    """The oracle alone for one job (its ``surface`` gives the point count): the floor columns, no prediction."""
    started = time.perf_counter()
    floor = None
    if job.surface is not None:
        floor = floor_scores(job.surface, KDTree(as_cloud(job.gt, "ground-truth")), job.geometry, taus)
    return FrameRow(job.frame_uid, job.session_id, job.view, {}, None, floor, time.perf_counter() - started)


def frame_rows(
    jobs: Iterable[ScoreJob], taus: Sequence[float], workers: int, progress: Callable[[int], None] | None = None
) -> Iterator[FrameRow]:
    """The row of each job, in the jobs' order, scored on ``workers`` threads (one OpenMP thread each)."""
    if workers < 1:
        raise MetricError(f"workers must be at least 1, got {workers}")
    chosen = tuple(taus)
    with ThreadPoolExecutor(max_workers=workers, initializer=limit_openmp_this_thread) as pool:
        pending: deque[Future[FrameRow]] = deque()
        try:
            for job in jobs:
                if len(pending) >= CHUNK * workers:
                    yield _done(pending.popleft(), progress)
                pending.append(pool.submit(score_job, job, chosen))
            while pending:
                yield _done(pending.popleft(), progress)
        finally:
            for future in pending:
                future.cancel()


def _done(future: Future[FrameRow], progress: Callable[[int], None] | None) -> FrameRow:
    row = future.result()
    if progress is not None:
        progress(1)
    return row
