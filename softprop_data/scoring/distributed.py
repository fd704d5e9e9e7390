"""Scoring on Dask: chunks of frames map to tasks; the per-frame rows come back and reduce in the client.

A task opens the dataset and the submission itself (read-only, by path) and scores its frames
with the same per-frame code as a local run (``softprop_data.scoring.rows``). Rows are small (about
25 numbers per frame and view), so they return whole; the client concatenates them in frame order,
and ``score_submission`` aggregates them with the same function as a local run: the results equal
a local run's exactly.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from softprop_data.metrics.distances import limit_openmp_this_thread
from softprop_data.scheduler import Scheduler, dask_client, run_tasks
from softprop_data.scoring.inputs import frame_jobs
from softprop_data.scoring.labels import open_scored_dataset
from softprop_data.scoring.rows import FrameRow, frame_rows
from softprop_data.scoring.submission import open_submission

__all__ = ["MAX_FRAMES_PER_TASK", "score_chunk", "score_rows"]

MAX_FRAMES_PER_TASK = 1024
_TASKS_PER_THREAD = 4  # enough tasks to balance uneven frames, few enough to keep the overhead small


def score_rows(
    dataset_path: str | os.PathLike[str],
    submission_path: str | os.PathLike[str],
    labels_path: str | os.PathLike[str] | None,
    uids: Sequence[str],
    taus_mm: Sequence[float],
    scheduler: Scheduler,
    workers: int,
    progress: Callable[[int], None] | None = None,
) -> list[FrameRow]:
    """The per-(frame, view) rows of ``uids`` in their order, scored on the Dask ``scheduler``."""
    dataset, submission = str(Path(dataset_path).absolute()), str(Path(submission_path).absolute())
    labels = None if labels_path is None else str(Path(labels_path).absolute())
    with dask_client(scheduler, workers) as client:
        threads = max(1, sum(client.nthreads().values()))
        size = min(MAX_FRAMES_PER_TASK, max(1, math.ceil(len(uids) / (threads * _TASKS_PER_THREAD))))
        tasks = [
            (dataset, submission, labels, list(uids[start : start + size]), tuple(taus_mm))
            for start in range(0, len(uids), size)
        ]
        chunks = run_tasks(client, "score", score_chunk, tasks, _rows_done(progress))
    return [row for chunk in chunks for row in chunk]


def _rows_done(progress: Callable[[int], None] | None) -> Callable[[list[FrameRow]], None] | None:
    if progress is None:
        return None
    advance = progress
    return lambda rows: advance(len(rows))


def score_chunk(
    dataset_path: str, submission_path: str, labels_path: str | None, uids: list[str], taus_mm: tuple[float, ...]
) -> list[FrameRow]:
    """The task: open the files read-only and score ``uids`` as a local run does, on one thread."""
    limit_openmp_this_thread()
    with open_scored_dataset(dataset_path, labels_path) as dataset, open_submission(submission_path) as submission:
        return list(frame_rows(frame_jobs(dataset, submission, uids), taus_mm, 1))
