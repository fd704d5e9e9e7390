"""Shape-reconstruction metrics: plain numpy clouds in mm in, numbers out (no HDF5 here).

Functional core per frame (:func:`score_frame`), aggregation over frames and sessions
(:func:`aggregate`, :func:`aggregate_rows`), and the DeepSoRo paper's and script's numbers.
"""

from __future__ import annotations

from softprop_data.metrics.aggregate import aggregate, aggregate_rows, relative_error
from softprop_data.metrics.distances import nearest_distances
from softprop_data.metrics.errors import MetricError
from softprop_data.metrics.frame import (
    DEFAULT_TAUS_MM,
    FrameScores,
    legacy_deepsoro,
    score_frame,
    scores_from_distances,
)
from softprop_data.metrics.occlusion import occluded_filter
from softprop_data.metrics.parallel import score_frames_parallel

__all__ = [
    "DEFAULT_TAUS_MM",
    "METRIC_VERSION",
    "FrameScores",
    "MetricError",
    "aggregate",
    "aggregate_rows",
    "legacy_deepsoro",
    "nearest_distances",
    "occluded_filter",
    "relative_error",
    "score_frame",
    "score_frames_parallel",
    "scores_from_distances",
]

METRIC_VERSION = "softprop-metrics/1.0"
