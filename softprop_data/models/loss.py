"""The paper's multi-view Chamfer loss, in normalised units.

D_Chamfer(A, B) = 1/(2|A|) sum_a min_b ||a - b|| + 1/(2|B|) sum_b min_a ||b - a||  (L2, not squared)

L = sum over views i of (1 / C_i) sum over the C_i frames of the batch that have view i of
D_Chamfer(prediction of decoder i, ground truth of view i): a decoder only learns from the
frames in which its view was captured.

How it is computed (``chamfer_distance``): the nearest neighbours are searched without autograd,
on the |a|^2 + |b|^2 - 2 a.b matrix (batched matrix products, a few frames at a time), and only
the distances to them are computed differentiably, from the points' differences. The gradient is
the one of the minimum (it flows to the nearest point), but autograd keeps O(points) instead of
the (B, P, G) matrix and its backward pass: about 5x faster on a CPU at 1,024 x 1,024 points.
The distances are also more exact than the expansion's (``dense_chamfer_distance``, the former
implementation, kept as the reference: the two agree to float rounding). ``multiview_chamfer``
makes one such call for all views of a batch.

The whole-body target (``visible_chamfer``, ``--target body``): one prediction P of the whole body,
against the views' partial clouds G_i and the predicted points V_i subset of P that view i could
have seen (``placement.py``, the scoring's visibility test under the recorded pose):

D(P; G, V) = 1/2 (1 / sum_i |G_i|) sum_i sum_{g in G_i} min_{p in P} ||g - p||
           + 1/2 mean over the views with V_i non-empty of (1/|V_i|) sum_{p in V_i} min_{g in G_i} ||p - g||

so every measured point pulls the prediction (GT -> prediction over all points), and a predicted
point is charged only by a view that could have seen it (prediction -> GT over the visible ones).
The loss of a batch is the mean of D over its frames that have any ground truth.

Truth supervision (``truth_chamfer``, ``--supervision truth``, whole-body target only): D_Chamfer
between the prediction and area samples of the frame's noiseless truth surface (the whole body,
every side of it), the mean over the batch's frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

__all__ = [
    "SUPERVISIONS",
    "batch_visible_chamfer",
    "chamfer_distance",
    "dense_chamfer_distance",
    "dense_multiview_chamfer",
    "multiview_chamfer",
    "truth_chamfer",
    "visible_chamfer",
]

SUPERVISIONS = ("clouds", "truth")
"""What a network learns from: the views' partial clouds (the paper's), or the whole truth surface."""

_EPSILON = 1e-12  # keeps the square root differentiable where a point sits exactly on another
_SEARCH_ELEMENTS = 1 << 20  # the nearest-neighbour search takes frames in chunks of at most this many pairs


def _nearest(prediction: torch.Tensor, truth: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For each predicted point the index of its nearest valid truth point (B, P), and for each truth
    point the index of its nearest predicted point (B, G); no autograd."""
    batch, points, width = prediction.shape[0], prediction.shape[1], truth.shape[1]
    to_truth = torch.zeros((batch, points), dtype=torch.int64, device=prediction.device)
    to_prediction = torch.zeros((batch, width), dtype=torch.int64, device=prediction.device)
    if points == 0 or width == 0:
        return to_truth, to_prediction
    padded = not bool(valid.all())
    step = max(1, _SEARCH_ELEMENTS // (points * width))
    with torch.no_grad():
        prediction_sq, truth_sq = prediction.square().sum(dim=2), truth.square().sum(dim=2)
        for start in range(0, batch, step):
            rows = slice(start, start + step)
            # |b|^2 - 2 a.b + |a|^2, fused into one product and one in-place add
            squared = torch.baddbmm(truth_sq[rows, None, :], prediction[rows], truth[rows].transpose(1, 2), alpha=-2.0)
            squared.add_(prediction_sq[rows, :, None])
            to_prediction[rows] = squared.argmin(dim=1)  # padded truth points get an index, then no weight
            if padded:
                squared.masked_fill_(~valid[rows, None, :], float("inf"))
            to_truth[rows] = squared.argmin(dim=2)
    return to_truth, to_prediction


def _gather(points: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    return points.gather(1, indices[:, :, None].expand(-1, -1, points.shape[2]))


def chamfer_distance(prediction: torch.Tensor, truth: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Per-frame Chamfer (B,) between (B, P, 3) predictions and (B, G, 3) truths padded past ``lengths``.

    A frame with no truth point (length 0) has an infinite distance, as the dense formula gives."""
    valid = torch.arange(truth.shape[1], device=truth.device)[None, :] < lengths[:, None]  # (B, G)
    to_truth, to_prediction = _nearest(prediction, truth, valid)
    forward_squared = (prediction - _gather(truth, to_truth)).square().sum(dim=2)
    forward = (forward_squared + _EPSILON).sqrt().mean(dim=1)
    forward = forward.masked_fill(lengths <= 0, float("inf"))
    backward_squared = (truth - _gather(prediction, to_prediction)).square().sum(dim=2).masked_fill(~valid, 0)
    backward = ((backward_squared + _EPSILON).sqrt() * valid).sum(dim=1) / lengths.clamp_min(1)
    return 0.5 * forward + 0.5 * backward


def dense_chamfer_distance(prediction: torch.Tensor, truth: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """The same as ``chamfer_distance``, differentiated through the whole (B, P, G) matrix of squared
    distances (the former implementation; the reference for the tests and ``benchmarks/bench_train.py``)."""
    # |a|^2 + |b|^2 - 2 a.b: one matrix product; the rounding is far below a point spacing in normalised units
    squared = (
        prediction.square().sum(dim=2)[:, :, None]
        + truth.square().sum(dim=2)[:, None, :]
        - 2.0 * torch.bmm(prediction, truth.transpose(1, 2))
    )
    valid = torch.arange(truth.shape[1], device=truth.device)[None, :] < lengths[:, None]  # (B, G)
    squared = squared.masked_fill(~valid[:, None, :], float("inf"))
    forward = (squared.min(dim=2).values.clamp_min(0) + _EPSILON).sqrt().mean(dim=1)
    backward_squared = squared.min(dim=1).values.masked_fill(~valid, 0).clamp_min(0)
    backward = ((backward_squared + _EPSILON).sqrt() * valid).sum(dim=1) / lengths.clamp_min(1)
    return 0.5 * forward + 0.5 * backward


def dense_multiview_chamfer(
    codes: torch.Tensor,
    decode: Callable[[str, torch.Tensor], torch.Tensor],
    clouds: torch.Tensor,
    lengths: torch.Tensor,
    present: torch.Tensor,
    views: Sequence[str],
) -> torch.Tensor:
    """``multiview_chamfer`` as it was before issue #19: one ``dense_chamfer_distance`` call per view
    (the baseline of ``benchmarks/bench_train.py``)."""
    total = codes.new_zeros(())
    for position, view in enumerate(views):
        frames = present[:, position]
        if bool(frames.any()):
            distance = dense_chamfer_distance(
                decode(view, codes[frames]), clouds[frames, position], lengths[frames, position]
            )
            total = total + distance.mean()
    return total


def multiview_chamfer(
    codes: torch.Tensor,
    decode: Callable[[str, torch.Tensor], torch.Tensor],
    clouds: torch.Tensor,
    lengths: torch.Tensor,
    present: torch.Tensor,
    views: Sequence[str],
) -> torch.Tensor:
    """The summed per-view mean Chamfer; each view's decoder sees only the frames that have it.

    ``codes`` is (B, K), ``decode(view, codes)`` gives (b, P, 3), ``clouds`` is (B, V, G, 3)
    padded past ``lengths`` (B, V), and ``present`` (B, V) says which frames captured which view.
    The views' predictions go through one ``chamfer_distance`` call (per-frame distances do not
    depend on which frames share the call); the sum is taken view by view, in ``views`` order.
    """
    predictions, truths, counts = [], [], []
    selected_lengths = []
    for position, view in enumerate(views):
        frames = present[:, position]
        if not bool(frames.any()):
            continue
        predictions.append(decode(view, codes[frames]))
        truths.append(clouds[frames, position])
        selected_lengths.append(lengths[frames, position])
        counts.append(predictions[-1].shape[0])
    total = codes.new_zeros(())
    if not predictions:
        return total
    if len({prediction.shape[1:] for prediction in predictions}) == 1:
        joined = predictions[0] if len(predictions) == 1 else torch.cat(predictions)
        truth = truths[0] if len(truths) == 1 else torch.cat(truths)
        distances = chamfer_distance(joined, truth, torch.cat(selected_lengths)).split(counts)
    else:  # decoders giving different point counts cannot share a call
        distances = tuple(map(chamfer_distance, predictions, truths, selected_lengths))
    for distance in distances:
        total = total + distance.mean()
    return total


def visible_chamfer(
    prediction: torch.Tensor, clouds: torch.Tensor, lengths: torch.Tensor, present: torch.Tensor, visible: torch.Tensor
) -> torch.Tensor:
    """Per-frame whole-body distance D (B,) (module doc) of (B, P, 3) predictions against (B, V, G, 3) views
    padded past ``lengths`` (B, V), ``present`` (B, V), with ``visible`` (B, V, P) the points each view saw.

    A frame with no truth point in any view gets 0 (``batch_visible_chamfer`` leaves it out)."""
    batch = prediction.shape[0]
    measured = lengths * present
    pulled = prediction.new_zeros(batch)
    charged = prediction.new_zeros(batch)
    charging_views = prediction.new_zeros(batch)
    positions = torch.arange(clouds.shape[2], device=clouds.device)[None, :]
    for column in range(clouds.shape[1]):
        truth, valid = clouds[:, column], positions < measured[:, column : column + 1]
        to_truth, to_prediction = _nearest(prediction, truth, valid)
        backward_squared = (truth - _gather(prediction, to_prediction)).square().sum(dim=2)
        pulled = pulled + ((backward_squared + _EPSILON).sqrt() * valid).sum(dim=1)
        weights = visible[:, column] & (measured[:, column : column + 1] > 0)
        forward_squared = (prediction - _gather(truth, to_truth)).square().sum(dim=2)
        seen = weights.sum(dim=1)
        forward = ((forward_squared + _EPSILON).sqrt() * weights).sum(dim=1) / seen.clamp_min(1)
        charged, charging_views = charged + forward, charging_views + (seen > 0)
    backward = pulled / measured.sum(dim=1).clamp_min(1)
    return 0.5 * backward + 0.5 * charged / charging_views.clamp_min(1)


def batch_visible_chamfer(
    prediction: torch.Tensor, clouds: torch.Tensor, lengths: torch.Tensor, present: torch.Tensor, visible: torch.Tensor
) -> torch.Tensor:
    """The mean of ``visible_chamfer`` over the frames with any ground truth (0 when none has)."""
    distances = visible_chamfer(prediction, clouds, lengths, present, visible)
    measured = (lengths * present).sum(dim=1) > 0
    if not bool(measured.any()):
        return prediction.sum() * 0.0
    return distances[measured].mean()


def truth_chamfer(prediction: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """The mean D_Chamfer of (B, P, 3) predictions against (B, T, 3) samples of each frame's truth surface."""
    lengths = torch.full((truth.shape[0],), truth.shape[1], dtype=torch.int64, device=truth.device)
    return chamfer_distance(prediction, truth, lengths).mean()
