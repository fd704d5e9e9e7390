"""Shape-reconstruction metrics: plain numpy clouds in mm in, numbers out (no HDF5 here).

Functional core per frame (:func:`scores_from_distances` over the two distance arrays, and
:func:`score_view`, protocol 1.1's one pass per (frame, view): distances, visibility by a depth test,
every metric, the floor), aggregation over frames and sessions (:func:`aggregate`,
:func:`aggregate_rows`), and the DeepSoRo paper's and script's numbers.
"""

from __future__ import annotations

from softprop_data.metrics.aggregate import aggregate, aggregate_rows, relative_error
from softprop_data.metrics.distances import KDTree, kd_tree, nearest_distances, tree_distances
from softprop_data.metrics.errors import MetricError
from softprop_data.metrics.frame import (
    DEFAULT_TAUS_MM,
    HD_PERCENTILE,
    LEGACY_KEY,
    FrameScores,
    legacy_deepsoro_m2,
    score_frame,
    scores_from_distances,
    visible_scores,
)
from softprop_data.metrics.oracle import frame_seed, poisson_spacing, sample_surface, surface_area
from softprop_data.metrics.parallel import score_frames_parallel
from softprop_data.metrics.protocol import VISIBLE, Surface, ViewGeometry, ViewScores, floor_scores, score_view
from softprop_data.metrics.visibility import (
    DEPTH_TOLERANCE,
    RADIUS_FACTOR,
    depth_tolerance_mm,
    kinect_sigma_mm,
    neighbour_spacing,
    pixel_classes,
    visible_points,
)

__all__ = [
    "DEFAULT_TAUS_MM",
    "DEPTH_TOLERANCE",
    "HD_PERCENTILE",
    "LEGACY_KEY",
    "METRIC_VERSION",
    "METRIC_VERSION_1_0",
    "RADIUS_FACTOR",
    "VISIBLE",
    "FrameScores",
    "KDTree",
    "MetricError",
    "Surface",
    "ViewGeometry",
    "ViewScores",
    "aggregate",
    "aggregate_rows",
    "depth_tolerance_mm",
    "floor_scores",
    "frame_seed",
    "kd_tree",
    "kinect_sigma_mm",
    "legacy_deepsoro_m2",
    "nearest_distances",
    "neighbour_spacing",
    "pixel_classes",
    "poisson_spacing",
    "relative_error",
    "sample_surface",
    "score_frame",
    "score_frames_parallel",
    "score_view",
    "scores_from_distances",
    "surface_area",
    "tree_distances",
    "visible_points",
    "visible_scores",
]

METRIC_VERSION = "softprop-metrics/1.1"
METRIC_VERSION_1_0 = "softprop-metrics/1.0"  # results.json files scored before 1.1: still readable, labelled
