"""The errors of the scoring package."""

from __future__ import annotations

from softprop_data.errors import SoftPropError

__all__ = ["FloorError", "LabelsError", "ResultsError", "SubmissionError"]


class SubmissionError(SoftPropError):
    """A submission file is malformed, unsafe, or does not fit the dataset and split."""


class LabelsError(SoftPropError):
    """A labels file is malformed or does not belong to the public file it is scored with."""


class ResultsError(SoftPropError):
    """A ``results.json`` that cannot be read, or was scored under another metric version than the one needed."""


class FloorError(SoftPropError):
    """No floor can be computed: the dataset carries no noiseless truth."""
