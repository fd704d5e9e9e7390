"""Per-frame scores of a predicted cloud against its ground-truth cloud (the functional core)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.distances import as_cloud, nearest_distances

__all__ = ["DEFAULT_TAUS_MM", "FrameScores", "legacy_deepsoro", "score_frame", "scores_from_distances"]

# 5 mm is about the Kinect depth noise at DeepSoRo's ~0.6 m range and 2% of the 250 mm balloon;
# 10 mm allows twice that. Both sit well under the bodies' sizes, so F stays informative.
DEFAULT_TAUS_MM: tuple[float, ...] = (5.0, 10.0)


def _tau_key(tau_mm: float) -> str:
    return f"{tau_mm:g}mm"


@dataclass(frozen=True)
class FrameScores:
    """Scores of one frame, distances in mm.

    With ``d(p, Q) = min_q ||p - q||_2``, P the prediction and G the ground truth:

    - ``hausdorff_pred_to_gt_mm = max_p d(p, G)``, ``hausdorff_gt_to_pred_mm = max_g d(g, P)``
    - ``hausdorff_mm`` = the larger of the two (DeepSoRo's d_H)
    - ``chamfer_mm = mean_p d(p, G) / 2 + mean_g d(g, P) / 2`` (DeepSoRo's, L2 not squared)
    - ``chamfer_squared_mm2``: the same with squared distances, in mm²
    - ``precision[tau]`` = share of p with d(p, G) <= tau, ``recall[tau]`` = share of g with
      d(g, P) <= tau, ``fscore[tau] = 2PR / (P + R)`` (0 when P = R = 0); keys are tau in mm
    """

    hausdorff_mm: float
    hausdorff_pred_to_gt_mm: float
    hausdorff_gt_to_pred_mm: float
    chamfer_mm: float
    chamfer_squared_mm2: float
    fscore: Mapping[float, float]
    precision: Mapping[float, float]
    recall: Mapping[float, float]

    def as_row(self) -> dict[str, float]:
        """Flat columns: the distances by field name, then ``fscore@5mm``, ``precision@5mm``..."""
        row = {
            "hausdorff_mm": self.hausdorff_mm,
            "hausdorff_pred_to_gt_mm": self.hausdorff_pred_to_gt_mm,
            "hausdorff_gt_to_pred_mm": self.hausdorff_gt_to_pred_mm,
            "chamfer_mm": self.chamfer_mm,
            "chamfer_squared_mm2": self.chamfer_squared_mm2,
        }
        for name, values in (("fscore", self.fscore), ("precision", self.precision), ("recall", self.recall)):
            row.update({f"{name}@{_tau_key(tau)}": value for tau, value in values.items()})
        return row


def _fscore(precision: float, recall: float) -> float:
    total = precision + recall
    return 2.0 * precision * recall / total if total > 0.0 else 0.0


def scores_from_distances(
    pred_to_gt_mm: npt.NDArray[np.float64],
    gt_to_pred_mm: npt.NDArray[np.float64],
    taus_mm: Sequence[float] = DEFAULT_TAUS_MM,
) -> FrameScores:
    """The frame's scores from its nearest distances: ``d(p, G)`` per predicted point and ``d(g, P)`` per GT point."""
    forward, backward = float(pred_to_gt_mm.max()), float(gt_to_pred_mm.max())
    precision = {float(tau): float(np.count_nonzero(pred_to_gt_mm <= tau)) / pred_to_gt_mm.size for tau in taus_mm}
    recall = {float(tau): float(np.count_nonzero(gt_to_pred_mm <= tau)) / gt_to_pred_mm.size for tau in taus_mm}
    return FrameScores(
        hausdorff_mm=max(forward, backward),
        hausdorff_pred_to_gt_mm=forward,
        hausdorff_gt_to_pred_mm=backward,
        chamfer_mm=0.5 * float(pred_to_gt_mm.mean()) + 0.5 * float(gt_to_pred_mm.mean()),
        chamfer_squared_mm2=0.5 * float(np.dot(pred_to_gt_mm, pred_to_gt_mm)) / pred_to_gt_mm.size
        + 0.5 * float(np.dot(gt_to_pred_mm, gt_to_pred_mm)) / gt_to_pred_mm.size,
        fscore={tau: _fscore(precision[tau], recall[tau]) for tau in precision},
        precision=precision,
        recall=recall,
    )


def score_frame(pred: npt.ArrayLike, gt: npt.ArrayLike, taus_mm: Sequence[float] = DEFAULT_TAUS_MM) -> FrameScores:
    """Score a predicted cloud (N, 3) against its ground truth (M, 3), both in mm in one frame.

    Raises :class:`MetricError` naming the cloud that is empty or malformed.
    """
    prediction, truth = as_cloud(pred, "predicted"), as_cloud(gt, "ground-truth")
    return scores_from_distances(nearest_distances(prediction, truth), nearest_distances(truth, prediction), taus_mm)


def legacy_deepsoro(pred: npt.ArrayLike, gt: npt.ArrayLike) -> float:
    """LEGACY: the number the official DeepSoRo test script reports, kept to compare with the paper.

    ``max_p min_g ||p - g||_2²`` in mm²: the script calls ``knn_points(pred, gt)`` twice (the
    second call should have been ``(gt, pred)``) and takes the max of the SQUARED distances,
    so it is one-sided (prediction to ground truth) and squared, not the Hausdorff distance
    the paper defines. Use :attr:`FrameScores.hausdorff_mm` for that.
    """
    distances = nearest_distances(as_cloud(pred, "predicted"), as_cloud(gt, "ground-truth"))
    return float(np.max(distances * distances))
