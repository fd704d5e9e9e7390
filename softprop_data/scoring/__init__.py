"""Scoring: the submission format and ``score``, which recomputes every number from the clouds.

``submission`` (the format), ``labels`` (hidden test clouds), ``rows`` (per-frame jobs and rows,
shared with ``distributed``, the Dask path), ``results`` (``results.json``), ``output`` (the folder)
and ``score`` (``score_submission``, which ties them together).
"""

from __future__ import annotations

from softprop_data.scoring.errors import LabelsError, SubmissionError
from softprop_data.scoring.submission import SubmissionInfo, SubmissionReader, SubmissionWriter, open_submission

__all__ = [
    "LabelsError",
    "SubmissionError",
    "SubmissionInfo",
    "SubmissionReader",
    "SubmissionWriter",
    "open_submission",
]
