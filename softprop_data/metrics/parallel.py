"""Scoring many frames on a thread pool, in order, with a bounded number in flight."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

import numpy.typing as npt

from softprop_data.metrics.distances import limit_openmp_this_thread
from softprop_data.metrics.errors import MetricError
from softprop_data.metrics.frame import DEFAULT_TAUS_MM, FrameScores, score_frame

__all__ = ["score_frames_parallel"]


def score_frames_parallel(
    pairs: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
    workers: int = 2,
) -> Iterator[FrameScores]:
    """:func:`score_frame` of each ``(pred, gt)`` pair, yielded in the pairs' order.

    Each thread scores whole frames with one OpenMP thread (pykdtree releases the GIL), which
    beats one frame at a time on all cores; at most ``2 * workers`` frames are in flight, so
    ``pairs`` may be a lazy stream of any length.
    """
    if workers < 1:
        raise MetricError(f"workers must be at least 1, got {workers}")
    taus = tuple(taus_mm)
    with ThreadPoolExecutor(max_workers=workers, initializer=limit_openmp_this_thread) as pool:
        pending: deque[Future[FrameScores]] = deque()
        for pred, gt in pairs:
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
            pending.append(pool.submit(score_frame, pred, gt, taus))
        while pending:
            yield pending.popleft().result()
