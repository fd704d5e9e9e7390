"""One scored (frame, view) under protocol 1.1, in one pass: both distance arrays, visibility, every metric, floor.

:func:`score_view` builds one k-d tree per cloud and queries each once (``d(p, G)`` and ``d(g, P)``);
the plain, visible and legacy numbers all derive from those two arrays (the visible mask reuses the
prediction's tree for its spacing). The floor (:func:`floor_scores`) is the oracle, the truth surface
sampled by area at the submission's point count, kept where the view sees it and scored the same way,
reusing the ground truth's tree: one more pass at most.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.distances import KDTree, as_cloud
from softprop_data.metrics.frame import DEFAULT_TAUS_MM, plain_and_visible_scores, scores_from_distances
from softprop_data.metrics.oracle import poisson_spacing, sample_surface_and_area
from softprop_data.metrics.visibility import RADIUS_FACTOR, neighbour_spacing, visible_points

__all__ = ["VISIBLE", "Surface", "ViewGeometry", "ViewScores", "floor_scores", "score_view"]

VISIBLE = "visible_"  # prefix of the visible protocol's columns


@dataclass(frozen=True)
class ViewGeometry:
    """Where a view saw the body from: the body-to-view transform, intrinsics, resolution and pixel classes."""

    T_view_body: npt.NDArray[np.float64]  # (4, 4)
    intrinsics: npt.NDArray[np.float64]  # (3, 3)
    resolution: tuple[int, int]  # (width, height)
    pixel_class: npt.NDArray[np.uint8] | npt.NDArray[np.bool_] | None  # (H, W); None: the view has no mask


@dataclass(frozen=True)
class Surface:
    """The frame's noiseless truth surface (body frame, mm) and how to sample its oracle."""

    vertices: npt.NDArray[np.floating]
    faces: npt.NDArray[np.integer]
    count: int  # points to sample: the submission's for this frame and view
    seed: int  # oracle.frame_seed(uid)


@dataclass(frozen=True)
class ViewScores:
    """The columns of one scored (frame, view): plain (with the legacy number), visible, and the floor."""

    plain: dict[str, float]
    visible: dict[str, float] | None  # None: the view has no mask (or no visible predicted point)
    floor: dict[str, float] | None  # the oracle's plain and visible_ columns; None: no truth
    floor_seconds: float = 0.0  # thread time spent on the floor


def _visible(
    points: npt.NDArray[np.float64], geometry: ViewGeometry, spacing_mm: float, radius_factor: float, sigma: float
) -> npt.NDArray[np.bool_]:
    return visible_points(
        points,
        geometry.T_view_body,
        geometry.intrinsics,
        geometry.pixel_class,
        spacing_mm,
        resolution=geometry.resolution,
        radius_factor=radius_factor,
        sigma_scale=sigma,
    )


def floor_scores(
    surface: Surface,
    gt_tree: KDTree,
    geometry: ViewGeometry | None,
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
    *,
    radius_factor: float = RADIUS_FACTOR,
    sigma_scale: float = 3.0,
) -> dict[str, float] | None:
    """The oracle's columns: ``surface.count`` area samples S of the truth surface, scored by the visible
    protocol: oracle -> GT over the samples the view sees (true pixel classes; all of them without a
    geometry), GT -> oracle against all of S. The same numbers go under the plain and the ``visible_``
    names: they are what a perfect prediction of the seen surface would score under plain scoring, up to
    GT -> prediction searching the whole surface. None when the view sees no sample."""
    samples, area = sample_surface_and_area(surface.vertices, surface.faces, surface.count, surface.seed)
    seen = samples
    if geometry is not None:
        spacing = poisson_spacing(area, surface.count)
        seen = samples[_visible(samples, geometry, spacing, radius_factor, sigma_scale)]
    if len(seen) == 0:
        return None
    oracle_to_gt = gt_tree.distances(seen)
    gt_to_oracle = KDTree(samples).distances(gt_tree.cloud)
    row = scores_from_distances(oracle_to_gt, gt_to_oracle, taus_mm).as_row()
    if geometry is not None and geometry.pixel_class is not None:
        row.update({f"{VISIBLE}{key}": value for key, value in row.items() if not key.startswith("legacy")})
    return row


def score_view(
    pred: npt.ArrayLike,
    gt: npt.ArrayLike,
    geometry: ViewGeometry | None,
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
    surface: Surface | None = None,
    *,
    radius_factor: float = RADIUS_FACTOR,
    sigma_scale: float = 3.0,
) -> ViewScores:
    """Every column of one (frame, view) from one query each way (see the module doc)."""
    prediction, truth = as_cloud(pred, "predicted"), as_cloud(gt, "ground-truth")
    gt_tree, pred_tree = KDTree(truth), KDTree(prediction)
    pred_to_gt, gt_to_pred = gt_tree.distances(prediction), pred_tree.distances(truth)
    mask = None
    if geometry is not None and geometry.pixel_class is not None:
        mask = _visible(prediction, geometry, neighbour_spacing(pred_tree), radius_factor, sigma_scale)
    plain_scores, visible_scores = plain_and_visible_scores(pred_to_gt, gt_to_pred, mask, taus_mm)
    plain = plain_scores.as_row()
    visible = None if visible_scores is None else visible_scores.as_row(legacy=False)
    floor, seconds = None, 0.0
    if surface is not None:
        started = time.perf_counter()
        floor = floor_scores(surface, gt_tree, geometry, taus_mm, radius_factor=radius_factor, sigma_scale=sigma_scale)
        seconds = time.perf_counter() - started
    return ViewScores(plain, visible, floor, seconds)
