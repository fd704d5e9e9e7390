"""Scoring: the submission format and ``score``, which recomputes every number from the clouds."""

from __future__ import annotations

from softprop_data.scoring.submission import (
    SubmissionError,
    SubmissionInfo,
    SubmissionReader,
    SubmissionWriter,
    open_submission,
)

__all__ = ["SubmissionError", "SubmissionInfo", "SubmissionReader", "SubmissionWriter", "open_submission"]
