"""The multi-view Chamfer loss: the gathered implementation against the former dense one, kept here frozen."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

import softprop_data.models.loss as loss_module
from softprop_data.models.loss import chamfer_distance, dense_chamfer_distance, multiview_chamfer


def former_chamfer(prediction: torch.Tensor, truth: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """``chamfer_distance`` as it was before issue #19, word for word: the brute-force reference."""
    squared = (
        prediction.square().sum(dim=2)[:, :, None]
        + truth.square().sum(dim=2)[:, None, :]
        - 2.0 * torch.bmm(prediction, truth.transpose(1, 2))
    )
    valid = torch.arange(truth.shape[1], device=truth.device)[None, :] < lengths[:, None]
    squared = squared.masked_fill(~valid[:, None, :], float("inf"))
    forward = (squared.min(dim=2).values.clamp_min(0) + 1e-12).sqrt().mean(dim=1)
    backward_squared = squared.min(dim=1).values.masked_fill(~valid, 0).clamp_min(0)
    backward = ((backward_squared + 1e-12).sqrt() * valid).sum(dim=1) / lengths.clamp_min(1)
    return 0.5 * forward + 0.5 * backward


def former_multiview(
    codes: torch.Tensor,
    decode: Callable[[str, torch.Tensor], torch.Tensor],
    clouds: torch.Tensor,
    lengths: torch.Tensor,
    present: torch.Tensor,
    views: tuple[str, ...],
    distance: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] = former_chamfer,
) -> torch.Tensor:
    """``multiview_chamfer`` as it was: one call per view."""
    total = codes.new_zeros(())
    for position, view in enumerate(views):
        frames = present[:, position]
        if not bool(frames.any()):
            continue
        prediction = decode(view, codes[frames])
        total = total + distance(prediction, clouds[frames, position], lengths[frames, position]).mean()
    return total


def padded_clouds(
    batch: int, points: int, width: int, seed: int, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random (B, P, 3) predictions and (B, G, 3) truths, zero-padded past random lengths (one frame full)."""
    generator = torch.Generator().manual_seed(seed)
    prediction = torch.randn(batch, points, 3, generator=generator, dtype=dtype)
    truth = torch.randn(batch, width, 3, generator=generator, dtype=dtype)
    lengths = torch.randint(1, width + 1, (batch,), generator=generator)
    lengths[0] = width
    truth[torch.arange(width)[None, :] >= lengths[:, None]] = 0.0  # the collate's padding
    return prediction, truth, lengths


@pytest.mark.parametrize(("batch", "points", "width"), [(1, 1, 1), (3, 50, 40), (4, 64, 200), (2, 1024, 1024)])
def test_the_gathered_chamfer_gives_the_former_loss_and_gradient(batch: int, points: int, width: int) -> None:
    prediction, truth, lengths = padded_clouds(batch, points, width, seed=points + width)
    prediction.requires_grad_(True)
    got, expected = chamfer_distance(prediction, truth, lengths), former_chamfer(prediction, truth, lengths)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)  # other order of operations: float rounding
    (got_gradient,) = torch.autograd.grad(got.sum(), prediction)
    (expected_gradient,) = torch.autograd.grad(expected.sum(), prediction)
    torch.testing.assert_close(got_gradient, expected_gradient, rtol=1e-4, atol=1e-6)


def test_in_float64_the_gathered_chamfer_is_the_brute_force_definition() -> None:
    prediction, truth, lengths = padded_clouds(3, 30, 25, seed=5, dtype=torch.float64)
    got = chamfer_distance(prediction, truth, lengths).numpy()
    for frame in range(3):
        a, b = prediction[frame].numpy(), truth[frame, : int(lengths[frame])].numpy()
        distances = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
        expected = 0.5 * distances.min(axis=1).mean() + 0.5 * distances.min(axis=0).mean()
        np.testing.assert_allclose(got[frame], expected, rtol=1e-9)


def test_the_dense_reference_is_the_former_implementation_exactly() -> None:
    prediction, truth, lengths = padded_clouds(3, 40, 30, seed=2)
    assert torch.equal(dense_chamfer_distance(prediction, truth, lengths), former_chamfer(prediction, truth, lengths))


def test_the_search_chunking_does_not_change_a_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    prediction, truth, lengths = padded_clouds(5, 60, 70, seed=3)
    whole = chamfer_distance(prediction, truth, lengths)
    monkeypatch.setattr(loss_module, "_SEARCH_ELEMENTS", 1)  # one frame per chunk
    assert torch.equal(chamfer_distance(prediction, truth, lengths), whole)
    monkeypatch.setattr(loss_module, "_SEARCH_ELEMENTS", 2 * 60 * 70)  # two frames per chunk, a last one alone
    assert torch.equal(chamfer_distance(prediction, truth, lengths), whole)


def test_a_frame_without_truth_points_is_infinitely_far_as_before() -> None:
    prediction, truth, _ = padded_clouds(2, 5, 4, seed=4)
    lengths = torch.tensor([4, 0])
    got, expected = chamfer_distance(prediction, truth, lengths), former_chamfer(prediction, truth, lengths)
    assert torch.isinf(got[1]) and torch.isinf(expected[1])
    torch.testing.assert_close(got[0], expected[0])


def test_the_nearest_point_is_chosen_among_valid_truth_points_only() -> None:
    prediction = torch.tensor([[[0.0, 0.0, 0.0]]])
    truth = torch.tensor([[[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])  # the second point is padding, at the prediction
    got = chamfer_distance(prediction, truth, torch.tensor([1]))
    torch.testing.assert_close(got, torch.tensor([5.0]))


def decoders(views: tuple[str, ...], latent: int, points: int) -> dict[str, torch.nn.Module]:
    torch.manual_seed(0)
    return {view: torch.nn.Linear(latent, 3 * points) for view in views}


@pytest.mark.parametrize("views", [("front",), ("front", "back", "side")])
def test_one_batched_call_over_views_gives_the_per_view_loop(views: tuple[str, ...]) -> None:
    batch, latent, points, width = 6, 8, 20, 30
    layers = decoders(views, latent, points)

    def decode(view: str, codes: torch.Tensor) -> torch.Tensor:
        return layers[view](codes).reshape(len(codes), points, 3)  # type: ignore[no-any-return]

    generator = torch.Generator().manual_seed(9)
    codes = torch.randn(batch, latent, generator=generator)
    clouds = torch.randn(batch, len(views), width, 3, generator=generator)
    lengths = torch.randint(1, width + 1, (batch, len(views)), generator=generator)
    present = torch.rand(batch, len(views), generator=generator) < 0.7
    present[:, 0] = True
    if len(views) > 2:
        present[:, 2] = False  # a view no frame of the batch has
    got = multiview_chamfer(codes, decode, clouds, lengths, present, views)
    # the same distances per frame, summed in the same order: bit for bit the per-view loop of the new distance
    assert torch.equal(got, former_multiview(codes, decode, clouds, lengths, present, views, chamfer_distance))
    expected = former_multiview(codes, decode, clouds, lengths, present, views)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    weights = [layers[view].weight for position, view in enumerate(views) if bool(present[:, position].any())]
    for one, other in zip(torch.autograd.grad(got, weights), torch.autograd.grad(expected, weights), strict=True):
        torch.testing.assert_close(one, other, rtol=1e-4, atol=1e-6)


def test_decoders_of_different_point_counts_are_scored_view_by_view() -> None:
    sizes = {"front": 10, "back": 17}

    def decode(view: str, codes: torch.Tensor) -> torch.Tensor:
        return codes[:, : 3 * sizes[view]].reshape(len(codes), sizes[view], 3)

    codes = torch.randn(3, 60)
    clouds, lengths = torch.randn(3, 2, 12, 3), torch.full((3, 2), 12)
    present = torch.ones(3, 2, dtype=torch.bool)
    got = multiview_chamfer(codes, decode, clouds, lengths, present, ("front", "back"))
    expected = former_multiview(codes, decode, clouds, lengths, present, ("front", "back"))
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)


def test_a_batch_without_any_view_has_zero_loss() -> None:
    got = multiview_chamfer(
        torch.randn(2, 4),
        lambda view, codes: codes[:, :3, None].expand(-1, -1, 3),
        torch.zeros(2, 1, 5, 3),
        torch.zeros(2, 1, dtype=torch.int64),
        torch.zeros(2, 1, dtype=torch.bool),
        ("front",),
    )
    assert got.item() == 0.0
