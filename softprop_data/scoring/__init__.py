"""Scoring: the submission format and ``score``, which recomputes every number from the clouds.

``submission`` (the format), ``labels`` (hidden test clouds), ``rows`` (per-frame jobs and rows,
shared with ``distributed``, the Dask path), ``results`` (``results.json``), ``output`` (the folder)
and ``score`` (``score_submission``, which ties them together).
"""

from __future__ import annotations

from softprop_data.scoring.errors import FloorError, LabelsError, ResultsError, SubmissionError
from softprop_data.scoring.submission import SubmissionInfo, SubmissionReader, SubmissionWriter, open_submission

__all__ = [
    "FloorError",
    "FloorResult",
    "LabelsError",
    "ResultsError",
    "SubmissionError",
    "SubmissionInfo",
    "SubmissionReader",
    "SubmissionWriter",
    "open_submission",
    "score_floor",
]


def __getattr__(name: str) -> object:
    if name in ("score_floor", "FloorResult"):  # lazily: floor.py imports labels and splits
        from softprop_data.scoring import floor

        return getattr(floor, name)
    raise AttributeError(name)
