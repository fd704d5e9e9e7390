"""The rest baseline as a fair floor: the rest surface's part each view sees, not the whole 360-degree mesh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softprop_data.baselines import run_baseline
from softprop_data.baselines.rest import rest_shape
from softprop_data.format import open_dataset
from softprop_data.scoring.score import score_submission
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionInfo, SubmissionWriter, open_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import cited_fingerprint, make_split, manifest_sha256, read_manifest, write_manifest


@pytest.fixture(scope="module")
def scored(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("rest")
    config = SimulationConfig("balloon", frames=8, sessions=4, seed=1, depth_size=(64, 48))
    dataset = simulate(config, root / "balloon.h5", truth=True)
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", leakage=False), split)
    submission = root / "rest.h5"
    run_baseline("rest", dataset, split, submission)
    return {"root": root, "dataset": dataset, "split": split, "rest": submission}


def _whole_mesh_submission(paths: dict[str, Path]) -> Path:
    """The old rest baseline: the whole rest surface as one prediction for every view."""
    output = paths["root"] / "whole.h5"
    with open_dataset(paths["dataset"]) as dataset:
        whole = rest_shape(dataset).points.astype(np.float32)
        info = SubmissionInfo("whole", cited_fingerprint(dataset), manifest_sha256(paths["split"]))
        writer = SubmissionWriter(output, info, [ALL_VIEWS])
        for uid in read_manifest(paths["split"]).part("test").frame_uids:
            writer.add(uid, {ALL_VIEWS: whole})
        writer.close()
    return output


def test_each_view_gets_the_front_of_the_rest_surface_inside_its_image(scored: dict[str, Path]) -> None:
    with open_dataset(scored["dataset"]) as dataset, open_submission(scored["rest"]) as submission:
        assert sorted(submission.views) == sorted(dataset.views)
        whole = rest_shape(dataset).points
        for row, uid in enumerate(submission.frame_uids[:3]):
            index = dataset.index_of(uid)
            pose = dataset.pose(index)
            world_body = np.eye(4) if pose is None else pose.matrix
            for name, view in dataset.views.items():
                points = submission.cloud(name, row).astype(np.float64)
                transform = np.linalg.inv(view.extrinsics) @ world_body
                depth = points @ transform[:3, :3].T + transform[:3, 3]
                pixels = depth @ np.asarray(view.intrinsics).T
                u, v = pixels[:, 0] / pixels[:, 2], pixels[:, 1] / pixels[:, 2]
                assert 0 < len(points) < len(whole)
                assert (depth[:, 2] > 0).all() and (u > -1).all() and (u < view.resolution[0]).all()
                assert (v > -1).all() and (v < view.resolution[1]).all()
                behind = whole @ transform[:3, :3].T + transform[:3, 3]
                assert depth[:, 2].mean() < behind[:, 2].mean()  # the near side, not the back


def test_the_visible_rest_scores_far_better_than_the_whole_mesh_against_a_partial_view(
    scored: dict[str, Path],
) -> None:
    fair = score_submission(scored["dataset"], scored["split"], scored["rest"], scored["root"] / "fair").results
    whole = score_submission(
        scored["dataset"], scored["split"], _whole_mesh_submission(scored), scored["root"] / "whole-scores"
    ).results
    assert fair["chamfer_mm"]["mean"] < 0.7 * whole["chamfer_mm"]["mean"]
    assert fair["hausdorff_mm"]["mean"] < whole["hausdorff_mm"]["mean"]
