"""Per-frame scores of a predicted cloud against its ground-truth cloud (the functional core).

Every number of a frame comes from its two distance arrays, ``d(p, G)`` for every predicted point
and ``d(g, P)`` for every ground-truth point (:func:`scores_from_distances`); the visible variant
takes a subset of the first and all of the second (:func:`visible_scores`), so no metric makes a
nearest-neighbour query of its own.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.distances import as_cloud, nearest_distances
from softprop_data.metrics.errors import MetricError

__all__ = [
    "DEFAULT_TAUS_MM",
    "HD_PERCENTILE",
    "LEGACY_KEY",
    "FrameScores",
    "legacy_deepsoro_m2",
    "plain_and_visible_scores",
    "score_frame",
    "scores_from_distances",
    "visible_scores",
]

# 5 mm is about the Kinect depth noise at DeepSoRo's ~0.6 m range and 2% of the 250 mm balloon;
# 10 mm allows twice that. Both sit well under the bodies' sizes, so F stays informative.
DEFAULT_TAUS_MM: tuple[float, ...] = (5.0, 10.0)
HD_PERCENTILE = 95.0  # hd95_mm, as MONAI's compute_hausdorff_distance(percentile=95)
LEGACY_KEY = "legacy_deepsoro_m2"


def _tau_key(tau_mm: float) -> str:
    return f"{tau_mm:g}mm"


@dataclass(frozen=True)
class FrameScores:
    """Scores of one frame, distances in mm.

    With ``d(p, Q) = min_q ||p - q||_2``, P the prediction and G the ground truth:

    - ``hausdorff_pred_to_gt_mm = max_p d(p, G)``, ``hausdorff_gt_to_pred_mm = max_g d(g, P)``
    - ``hausdorff_mm`` = the larger of the two (DeepSoRo's d_H)
    - ``hd95_mm = max(P95_p d(p, G), P95_g d(g, P))``, numpy's linear percentile (MONAI's
      ``compute_hausdorff_distance(percentile=95)``): robust to a few outliers
    - ``chamfer_mm = mean_p d(p, G) / 2 + mean_g d(g, P) / 2`` (DeepSoRo's, L2 not squared)
    - ``chamfer_squared_mm2``: the same with squared distances, in mm²
    - ``precision[tau]`` = share of p with d(p, G) <= tau, ``recall[tau]`` = share of g with
      d(g, P) <= tau, ``fscore[tau] = 2PR / (P + R)`` (0 when P = R = 0); keys are tau in mm
    - ``legacy_deepsoro_m2 = max_p (d(p, G) / 1000)²`` in m²: see :func:`legacy_deepsoro_m2`
    """

    hausdorff_mm: float
    hausdorff_pred_to_gt_mm: float
    hausdorff_gt_to_pred_mm: float
    hd95_mm: float
    chamfer_mm: float
    chamfer_squared_mm2: float
    fscore: Mapping[float, float]
    precision: Mapping[float, float]
    recall: Mapping[float, float]
    legacy_deepsoro_m2: float

    def as_row(self, legacy: bool = True) -> dict[str, float]:
        """Flat columns: the distances by field name, ``fscore@5mm``, ``precision@5mm``..., then the legacy number."""
        row = {
            "hausdorff_mm": self.hausdorff_mm,
            "hausdorff_pred_to_gt_mm": self.hausdorff_pred_to_gt_mm,
            "hausdorff_gt_to_pred_mm": self.hausdorff_gt_to_pred_mm,
            "hd95_mm": self.hd95_mm,
            "chamfer_mm": self.chamfer_mm,
            "chamfer_squared_mm2": self.chamfer_squared_mm2,
        }
        for name, values in (("fscore", self.fscore), ("precision", self.precision), ("recall", self.recall)):
            row.update({f"{name}@{_tau_key(tau)}": value for tau, value in values.items()})
        if legacy:
            row[LEGACY_KEY] = self.legacy_deepsoro_m2
        return row


def _fscore(precision: float, recall: float) -> float:
    total = precision + recall
    return 2.0 * precision * recall / total if total > 0.0 else 0.0


@dataclass(frozen=True)
class _Direction:
    """What the scores take from one direction's distances (one pass over the array)."""

    size: int
    largest: float
    p95: float
    mean: float
    squares: float  # sum of squared distances
    within: dict[float, float]  # tau -> share of distances <= tau


def _direction(distances: npt.NDArray[np.float64], taus_mm: Sequence[float]) -> _Direction:
    return _Direction(
        size=distances.size,
        largest=float(distances.max()),
        p95=float(np.percentile(distances, HD_PERCENTILE, method="linear")),
        mean=float(distances.mean()),
        squares=float(np.dot(distances, distances)),
        within={float(tau): float(np.count_nonzero(distances <= tau)) / distances.size for tau in taus_mm},
    )


def _combine(forward: _Direction, backward: _Direction) -> FrameScores:
    precision, recall = forward.within, backward.within
    forward_m = forward.largest / 1000.0
    return FrameScores(
        hausdorff_mm=max(forward.largest, backward.largest),
        hausdorff_pred_to_gt_mm=forward.largest,
        hausdorff_gt_to_pred_mm=backward.largest,
        hd95_mm=max(forward.p95, backward.p95),
        chamfer_mm=0.5 * forward.mean + 0.5 * backward.mean,
        chamfer_squared_mm2=0.5 * forward.squares / forward.size + 0.5 * backward.squares / backward.size,
        fscore={tau: _fscore(precision[tau], recall[tau]) for tau in precision},
        precision=dict(precision),
        recall=dict(recall),
        legacy_deepsoro_m2=forward_m * forward_m,
    )


def _distances(pred_to_gt_mm: npt.ArrayLike, gt_to_pred_mm: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], ...]:
    forward_d = np.asarray(pred_to_gt_mm, dtype=np.float64)
    backward_d = np.asarray(gt_to_pred_mm, dtype=np.float64)
    if forward_d.size == 0 or backward_d.size == 0:
        raise MetricError("a frame needs at least one predicted and one ground-truth distance to score")
    return forward_d, backward_d


def scores_from_distances(
    pred_to_gt_mm: npt.NDArray[np.floating],
    gt_to_pred_mm: npt.NDArray[np.floating],
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
) -> FrameScores:
    """The frame's scores from its nearest distances: ``d(p, G)`` per predicted point and ``d(g, P)`` per GT point."""
    forward_d, backward_d = _distances(pred_to_gt_mm, gt_to_pred_mm)
    return _combine(_direction(forward_d, taus_mm), _direction(backward_d, taus_mm))


def visible_scores(
    pred_to_gt_mm: npt.NDArray[np.floating],
    gt_to_pred_mm: npt.NDArray[np.floating],
    visible: npt.NDArray[np.bool_],
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
) -> FrameScores | None:
    """The visible protocol: pred→GT over the visible predicted points, GT→pred over every GT point.

    ``d(p, G)`` restricted to ``visible`` and ``d(g, P)`` whole (every GT point against every predicted
    point): subsets of the two queries already made. None when no predicted point is visible.
    """
    if not visible.any():
        return None
    return scores_from_distances(pred_to_gt_mm[visible], gt_to_pred_mm, taus_mm)


def plain_and_visible_scores(
    pred_to_gt_mm: npt.NDArray[np.floating],
    gt_to_pred_mm: npt.NDArray[np.floating],
    visible: npt.NDArray[np.bool_] | None,
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
) -> tuple[FrameScores, FrameScores | None]:
    """:func:`scores_from_distances` and :func:`visible_scores` (None without a mask) of one frame, equal to
    calling both, with the GT→prediction half, which the two share, computed once."""
    forward_d, backward_d = _distances(pred_to_gt_mm, gt_to_pred_mm)
    backward = _direction(backward_d, taus_mm)
    plain = _combine(_direction(forward_d, taus_mm), backward)
    if visible is None or not visible.any():
        return plain, None
    return plain, _combine(_direction(forward_d[visible], taus_mm), backward)


def score_frame(pred: npt.ArrayLike, gt: npt.ArrayLike, taus_mm: Sequence[float] = DEFAULT_TAUS_MM) -> FrameScores:
    """Score a predicted cloud (N, 3) against its ground truth (M, 3), both in mm in one frame.

    Raises :class:`MetricError` naming the cloud that is empty or malformed.
    """
    prediction, truth = as_cloud(pred, "predicted"), as_cloud(gt, "ground-truth")
    return scores_from_distances(nearest_distances(prediction, truth), nearest_distances(truth, prediction), taus_mm)


def legacy_deepsoro_m2(pred: npt.ArrayLike, gt: npt.ArrayLike) -> float:
    """LEGACY: the number the official DeepSoRo test script prints, in its units (m²), to compare with the paper.

    ``max_p min_g ||p - g||_2²`` with p and g in METRES: the script converts the clouds to metres,
    calls ``knn_points(pred, gt)`` twice (the second call should have been ``(gt, pred)``) and takes
    the max of the squared distances it returns, so the number is one-sided (prediction to ground
    truth), squared and in m², not the Hausdorff distance the paper defines. Computed here from the
    mm distances as ``(max_p d(p, G) / 1000)²`` in float64, which equals the script's float32 metre
    arithmetic to float32 precision. Use :attr:`FrameScores.hausdorff_mm` for the paper's metric.
    """
    return score_frame(pred, gt).legacy_deepsoro_m2
