"""A small simulated dataset with a split, submissions made from its ground truth, and synthetic entries."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.format import open_dataset
from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.viewer_data import encode_cloud
from softprop_data.scoring import SubmissionInfo, SubmissionWriter
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest


@dataclass(frozen=True)
class Scene:
    root: Path
    dataset: Path
    split: Path
    split_sha: str


def make_scene(root: Path, *, truth: bool = False) -> Scene:
    """Twelve balloon frames in three sessions (with visibility masks), split by session; ``truth``: noiseless truth."""
    dataset = simulate(
        SimulationConfig("balloon", frames=12, sessions=3, seed=1, image_size=(16, 16), depth_size=(64, 48)),
        root / "balloon.h5",
        truth=truth,
    )
    split = root / "split.json"
    sha = write_manifest(make_split(dataset, "session", leakage=False), split)
    return Scene(root, Path(dataset), split, sha)


def write_submission(
    scene: Scene, path: Path, shift_mm: float = 0.0, method: str = "shifted", training_split_sha256: str | None = None
) -> Path:
    """The test part's ground truth moved by ``shift_mm`` along x, as a submission."""
    manifest = json.loads(scene.split.read_text())
    with open_dataset(scene.dataset) as dataset:
        info = SubmissionInfo(
            method,
            dataset.fingerprint,
            scene.split_sha,
            runtime_ms_per_frame=1.5,
            hardware="cpu",
            training_split_sha256=training_split_sha256,
        )
        with SubmissionWriter(path, info, ["kinect0"]) as writer:
            for uid in manifest["parts"]["test"]["frame_uids"]:
                cloud = dataset.cloud("kinect0", dataset.index_of(uid))
                assert cloud is not None
                writer.add(uid, {"kinect0": cloud + np.array([shift_mm, 0.0, 0.0], np.float32)})
    return path


def _stats(mean: float) -> dict[str, float]:
    return {"count": 4.0, "mean": mean, "median": 0.8 * mean, "max": 2.0 * mean, "p90": 1.4 * mean, "p95": 1.5 * mean}


LEGACY = "softprop-metrics/1.0"
CURRENT = "softprop-metrics/1.1"
SCORING_FINGERPRINT = "c" * 64


def fake_floor(hausdorff: float, points: int | str = 10_000) -> dict[str, Any]:
    """A floor shaped like results.json's (and a board's floor row): the oracle's scores."""
    metrics = {
        "hausdorff_mm": _stats(hausdorff),
        "chamfer_mm": _stats(hausdorff / 10),
        "hd95_mm": _stats(hausdorff),
        "visible_hausdorff_mm": _stats(hausdorff),  # the oracle's visible and plain numbers are the same
    }
    return {
        "points": points,
        "metrics": metrics,
        "by_session": {key: {"s01": stats} for key, stats in metrics.items()},
        "mean_over_sessions": {key: stats["mean"] for key, stats in metrics.items()},
        "seconds": 0.5,
    }


def fake_viewer(hausdorff: float, points: int = 600, seed: int = 0) -> dict[str, Any]:
    """A viewer of four frames: a 100 mm sphere as the truth and the same sphere squashed as the prediction."""
    rng = np.random.default_rng(seed)
    frames = []
    for position, pick in enumerate(("worst", "worst", "worst", "median")):
        truth = rng.normal(size=(points, 3))
        truth = 100.0 * truth / np.linalg.norm(truth, axis=1, keepdims=True)
        prediction = truth * np.array([1.0, 1.0, 1.0 - 0.2 * (4 - position) / 4])
        gaps = np.abs(truth[:, 2] - prediction[:, 2])
        frames.append(
            {
                "pick": pick,
                "frame_uid": f"s08/{position:06d}",
                "session_id": "s08",
                "view": "kinect0",
                "hausdorff_mm": hausdorff * (4 - position) / 4,
                "points": {"truth": points, "prediction": points},
                "camera": None,
                "truth": encode_cloud(truth, gaps, seed + position, "truth"),
                "prediction": encode_cloud(prediction, gaps, seed + position + 10, "prediction"),
            }
        )
    return {"metric": "hausdorff_mm", "frames": frames}


V3_TOY = {"dataset": "sim-toy-seed32", "fingerprint": "3" * 64, "version": "softprop-metrics/1.1", "floor": 1.0}
"""fake_entry's arguments for an entry on a toy-v3 board (give ``split``: toy-v3-interp or toy-v3-compose)."""


def fake_entry(
    method: str,
    hausdorff: float,
    *,
    chamfer: float = 1.0,
    fscore: float = 0.5,
    submitted: str = "2026-01-01T00:00:00Z",
    sha: str | None = None,
    dataset: str = "toy",
    fingerprint: str = "f" * 64,
    split: str = "toy-session-0",
    split_sha: str = "5" * 64,
    description: str = "",
    version: str = LEGACY,
    floor: float | None = None,
    board_floor: float | None = None,
    scored: str | None = None,
    visible: float | None = None,
    reference: bool = False,
    viewer: dict[str, Any] | None = None,
) -> Entry:
    """An entry with results shaped like the scorer's, for ranking and rendering without scoring.

    ``version`` ``CURRENT`` makes a 1.1 entry: ``hd95_mm``, a scoring fingerprint, the results' floor
    (``floor``: its mean Hausdorff, None where the dataset has no truth) and the board's floor row
    (``board_floor``). ``visible``: the mean visible Hausdorff (default: ``hausdorff``, as for a sheet
    that the view sees whole). ``reference`` and ``viewer`` (``fake_viewer``) make a format 1.2 entry.
    """
    results: dict[str, Any] = {
        "hausdorff_mm": _stats(hausdorff),
        "visible_hausdorff_mm": _stats(hausdorff if visible is None else visible),
        "chamfer_mm": _stats(chamfer),
        "fscore@5mm": _stats(fscore),
        "relative_error": hausdorff / 100.0,
        "frames": 4,
        "by_session": {
            "hausdorff_mm": {"s01": _stats(hausdorff * 0.9), "s02": _stats(hausdorff * 1.1)},
            "chamfer_mm": {"s01": _stats(chamfer), "s02": _stats(chamfer)},
        },
        "metric_version": version,
    }
    if version != LEGACY:
        results["hd95_mm"] = _stats(0.9 * hausdorff)
        results["floor"] = None if floor is None else fake_floor(floor, "as submitted")
        results["floor_note"] = (
            "the oracle" if floor is not None else "the dataset carries no noiseless truth: no floor"
        )
        results["scoring_fingerprint"] = SCORING_FINGERPRINT
    return Entry(
        method=method,
        authors="tests",
        description=description,
        submission_sha256=sha or (method.encode().hex() + "0" * 64)[:64],
        dataset_name=dataset,
        dataset_fingerprint=fingerprint,
        split_name=split,
        split_sha256=split_sha,
        part="test",
        metric_version=version,
        package_version="0.1.0",
        hardware="cpu",
        submitted_utc=submitted,
        scored_utc=scored or submitted,
        runtime_ms_per_frame=2.0,
        results=results,
        scoring_fingerprint=None if version == LEGACY else SCORING_FINGERPRINT,
        board_floor=None if board_floor is None else fake_floor(board_floor),
        reference=reference,
        viewer=viewer,
    )
