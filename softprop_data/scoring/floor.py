"""``score_floor``: the oracle alone on a split part, at a fixed point count (a board's floor row)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.metrics import DEFAULT_TAUS_MM, METRIC_VERSION, Surface, ViewGeometry, frame_seed
from softprop_data.scoring.errors import FloorError
from softprop_data.scoring.inputs import has_truth, session_of, session_poses
from softprop_data.scoring.labels import open_scored_dataset
from softprop_data.scoring.results import FloorSummary, summarise_floor
from softprop_data.scoring.rows import ScoreJob, floor_row, limit_openmp
from softprop_data.splits import check_manifest, manifest_sha256, read_manifest

__all__ = ["FloorResult", "score_floor"]


@dataclass(frozen=True)
class FloorResult(FloorSummary):
    """The floor of a split part; ``to_dict()`` has the shape of ``results.json``'s ``floor``."""

    metric_version: str = METRIC_VERSION
    dataset_fingerprint: str = ""
    split_sha256: str = ""
    part: str = "test"

    def to_dict(self) -> dict[str, Any]:
        return FloorSummary.to_dict(self)


@limit_openmp()
def score_floor(
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    part: str = "test",
    points: int = 10_000,
    labels: str | os.PathLike[str] | None = None,
) -> FloorResult:
    """The oracle (truth surface, ``points`` area samples per frame and view, kept where the view sees it) scored
    on ``part``, as ``score`` scores a submission. Raises :class:`FloorError` when the dataset has no truth."""
    started = time.perf_counter()
    manifest = read_manifest(Path(split_path))
    with open_scored_dataset(dataset_path, labels) as dataset:
        check_manifest(manifest, dataset, str(split_path))
        if not has_truth(dataset):
            raise FloorError(
                f"{dataset_path}: the dataset carries no noiseless truth (/sessions/*/truth): no floor; "
                "simulate it with --truth"
            )
        locate = session_of(dataset)
        faces = np.asarray(dataset.body.rest_faces)
        rows = []
        for uid in sorted(manifest.part(part).frame_uids):
            index = dataset.index_of(uid)
            session, local = locate(index)
            block = dataset.truth_block(session, local, local + 1)
            if block is None or not bool(block[1][0]):
                continue
            poses = session_poses(dataset, session)
            if poses is not None and not poses[1][local]:
                continue
            world_body = np.eye(4) if poses is None else poses[0][local]
            for name, view in dataset.views.items():
                cloud = dataset.view_cloud(name, index)
                if cloud is None:
                    continue
                mask = cloud.pixel_class if cloud.pixel_class is not None else cloud.visibility
                T = np.linalg.inv(np.asarray(view.extrinsics, np.float64)) @ world_body
                geometry = ViewGeometry(T, np.asarray(view.intrinsics, np.float64), view.resolution, mask)
                surface = Surface(block[0][0], faces, points, frame_seed(uid))
                job = ScoreJob(uid, session, name, np.zeros((0, 3), np.float32), cloud.points, geometry, surface)
                rows.append(floor_row(job, DEFAULT_TAUS_MM))
    summary = summarise_floor(rows, points, time.perf_counter() - started)
    if summary is None:
        raise FloorError(f"{dataset_path}: no scored frame of part {part!r} has truth a view sees: no floor")
    return FloorResult(
        summary.metrics,
        summary.points,
        summary.seconds,
        dataset_fingerprint=manifest.dataset_fingerprint,
        split_sha256=manifest_sha256(Path(split_path)),
        part=part,
    )
