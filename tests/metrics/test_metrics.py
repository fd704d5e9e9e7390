"""softprop_data.metrics against brute-force numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from softprop_data.metrics import (
    METRIC_VERSION,
    MetricError,
    aggregate,
    aggregate_rows,
    legacy_deepsoro_m2,
    nearest_distances,
    relative_error,
    score_frame,
    score_frames_parallel,
)

TAUS = (0.05, 0.5, 5.0, 10.0, 100.0)


def brute_force(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    pairwise = np.sqrt(((pred[:, None, :] - gt[None, :, :]) ** 2).sum(axis=-1))
    forward, backward = pairwise.min(axis=1), pairwise.min(axis=0)
    row = {
        "hausdorff_mm": max(forward.max(), backward.max()),
        "hausdorff_pred_to_gt_mm": forward.max(),
        "hausdorff_gt_to_pred_mm": backward.max(),
        "chamfer_mm": 0.5 * forward.mean() + 0.5 * backward.mean(),
        "chamfer_squared_mm2": 0.5 * (forward**2).mean() + 0.5 * (backward**2).mean(),
        "hd95_mm": max(np.percentile(forward, 95), np.percentile(backward, 95)),
        "legacy_deepsoro_m2": (forward.max() / 1000.0) ** 2,
    }
    for tau in TAUS:
        p, r = (forward <= tau).mean(), (backward <= tau).mean()
        row[f"precision@{tau:g}mm"], row[f"recall@{tau:g}mm"] = p, r
        row[f"fscore@{tau:g}mm"] = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return row


def random_case(rng: np.random.Generator, index: int) -> tuple[np.ndarray, np.ndarray]:
    n, m = rng.integers(1, 150, size=2)
    kind = index % 5
    if kind == 0:  # duplicates
        pred = np.repeat(rng.normal(scale=20.0, size=(max(n // 3, 1), 3)), 3, axis=0)
        return pred, np.concatenate([pred[: max(m // 2, 1)], rng.normal(scale=20.0, size=(m, 3))])
    if kind == 1:  # single points
        return rng.normal(size=(1, 3)) * 10, rng.normal(size=(int(m) if index % 2 else 1, 3)) * 10
    if kind == 2:  # far apart
        return rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) + 1e4
    if kind == 3:  # 1 m from the origin, sub-mm structure
        centre = np.array([1000.0, -1000.0, 1000.0])
        return centre + rng.uniform(0, 0.8, (n, 3)), centre + rng.uniform(0, 0.8, (m, 3))
    return rng.normal(scale=30.0, size=(n, 3)), rng.normal(scale=30.0, size=(m, 3))


def test_version() -> None:
    assert METRIC_VERSION == "softprop-metrics/1.1"


def test_against_brute_force_200_cases() -> None:
    rng = np.random.default_rng(1234)
    for index in range(200):
        pred, gt = random_case(rng, index)
        got, want = score_frame(pred, gt, TAUS).as_row(), brute_force(pred, gt)
        assert got.keys() == want.keys()
        for key, value in want.items():
            assert got[key] == pytest.approx(value, rel=1e-6, abs=1e-12), (index, key)


def test_identical_clouds() -> None:
    cloud = np.random.default_rng(0).normal(size=(500, 3))
    scores = score_frame(cloud, cloud.copy())
    assert scores.hausdorff_mm == 0.0 and scores.chamfer_mm == 0.0
    assert all(value == 1.0 for value in scores.fscore.values())
    assert set(scores.as_row()) >= {"fscore@5mm", "precision@10mm", "recall@5mm"}


def test_empty_clouds_name_which() -> None:
    with pytest.raises(MetricError, match="predicted"):
        score_frame(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(MetricError, match="ground-truth"):
        score_frame(np.zeros((4, 3)), np.zeros((0, 3)))


def test_nearest_distances_float32_and_exact() -> None:
    rng = np.random.default_rng(5)
    queries, references = rng.normal(size=(300, 3)).astype(np.float32), rng.normal(size=(200, 3))
    want = np.sqrt(((queries.astype(np.float64)[:, None] - references[None]) ** 2).sum(-1)).min(1)
    got = nearest_distances(queries, references)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_legacy_is_the_official_scripts_float32_metre_number_in_square_metres() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        pred, gt = rng.normal(scale=50, size=(80, 3)), rng.normal(scale=50, size=(60, 3))
        pred_m, gt_m = (pred / 1000.0).astype(np.float32), (gt / 1000.0).astype(np.float32)  # the script's tensors
        squared = ((pred_m[:, None] - gt_m[None]) ** 2).sum(-1, dtype=np.float32)
        first = squared.min(axis=1)  # knn_points(pred, gt).dists: squared, per pred point, m^2
        second = squared.min(axis=1)  # the script's second call, again (pred, gt)
        official = float(max(first.max(), second.max()))
        assert legacy_deepsoro_m2(pred, gt) == pytest.approx(official, rel=1e-5)
        assert legacy_deepsoro_m2(pred, gt) == pytest.approx((score_frame(pred, gt).hausdorff_pred_to_gt_mm / 1e3) ** 2)


def test_hd95_is_the_larger_directed_95th_percentile_as_monai() -> None:
    rng = np.random.default_rng(11)
    pred, gt = rng.normal(scale=30, size=(101, 3)), rng.normal(scale=30, size=(57, 3))
    pairwise = np.sqrt(((pred[:, None] - gt[None]) ** 2).sum(-1))
    expected = max(np.percentile(pairwise.min(1), 95, method="linear"), np.percentile(pairwise.min(0), 95))
    assert score_frame(pred, gt).hd95_mm == pytest.approx(expected, rel=1e-12)
    outlier = np.concatenate([pred, [[1e4, 0.0, 0.0]]])
    assert score_frame(outlier, gt).hd95_mm < 2 * expected < score_frame(outlier, gt).hausdorff_mm


def test_aggregate_against_numpy() -> None:
    values = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
    got = aggregate(values)
    assert got["count"] == 8 and got["mean"] == np.mean(values) and got["max"] == 9.0
    assert got["median"] == np.median(values)
    for q in (90, 95, 99):
        assert got[f"p{q}"] == pytest.approx(np.percentile(values, q))
    with pytest.raises(MetricError):
        aggregate([])


def test_aggregate_rows_mean_over_sessions() -> None:
    rows = [{"session_id": "a", "h": 1.0}, {"session_id": "a", "h": 3.0}, {"session_id": "b", "h": 8.0}]
    got = aggregate_rows(rows, ["h"])["h"]
    assert got["overall"]["mean"] == 4.0 and got["overall"]["count"] == 3
    assert list(got["per_group"]) == ["a", "b"] and got["per_group"]["a"]["mean"] == 2.0
    assert got["mean_over_sessions"] == 5.0
    with pytest.raises(MetricError, match="'x'"):
        aggregate_rows(rows, ["x"])


def test_relative_error() -> None:
    assert relative_error(1.2, 400.0) == pytest.approx(0.003)
    with pytest.raises(MetricError):
        relative_error(1.0, 0.0)


def test_parallel_in_order_and_equal() -> None:
    rng = np.random.default_rng(3)
    pairs = [(rng.normal(size=(int(n), 3)), rng.normal(size=(200, 3))) for n in rng.integers(1, 300, 25)]
    got = list(score_frames_parallel(iter(pairs), TAUS, workers=3))
    assert got == [score_frame(p, g, TAUS) for p, g in pairs]
