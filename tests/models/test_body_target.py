"""The whole-body target (--target body): its visibility-aware loss against a brute-force reference, its
placement in the views, training to a /views/all submission the visible protocol scores, and its refusals."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import torch
from builders import strip_view_masks
from click.testing import CliRunner
from scipy.spatial.distance import cdist

from softprop_data.cli import main
from softprop_data.metrics.distances import KDTree
from softprop_data.metrics.visibility import neighbour_spacing, visible_points
from softprop_data.models import TrainConfig, predict, train
from softprop_data.models.data import FrameDataset, collate_frames
from softprop_data.models.loss import batch_visible_chamfer, visible_chamfer
from softprop_data.models.network import ModelConfig, ShapeNetwork
from softprop_data.models.placement import PlacementError, Placer
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

BODY = TrainConfig(epochs=2, batch_size=4, learning_rate=1e-3, image_size=(16, 16), latent=32, points=64, target="body")


def reference_visible_chamfer(
    prediction: np.ndarray, clouds: np.ndarray, lengths: np.ndarray, present: np.ndarray, visible: np.ndarray
) -> list[float]:
    """The module doc's formula, frame by frame, view by view, with every pairwise distance."""
    distances = []
    for frame in range(prediction.shape[0]):
        truths = [
            clouds[frame, view, : lengths[frame, view]] for view in range(clouds.shape[1]) if present[frame, view]
        ]
        truths = [truth for truth in truths if len(truth)]
        everything = np.concatenate(truths) if truths else np.zeros((0, 3))
        backward = cdist(everything, prediction[frame]).min(axis=1).mean() if len(everything) else 0.0
        charged = []
        for view in range(clouds.shape[1]):
            truth = clouds[frame, view, : lengths[frame, view]]
            seen = prediction[frame][visible[frame, view]]
            if present[frame, view] and len(truth) and len(seen):
                charged.append(cdist(seen, truth).min(axis=1).mean())
        distances.append(0.5 * backward + 0.5 * (float(np.mean(charged)) if charged else 0.0))
    return distances


def test_the_visible_chamfer_matches_its_formula_with_padding_absent_views_and_hidden_points() -> None:
    generator = np.random.default_rng(3)
    prediction = generator.normal(size=(4, 50, 3))
    clouds = generator.normal(size=(4, 3, 40, 3))
    lengths = np.array([[40, 12, 0], [5, 40, 40], [40, 40, 40], [0, 0, 0]])
    present = np.array([[True, True, False], [True, False, True], [True, True, True], [False, False, False]])
    visible = generator.random((4, 3, 50)) < 0.4
    visible[2, 1] = False  # a view that sees no predicted point charges nothing
    found = visible_chamfer(
        torch.from_numpy(prediction),
        torch.from_numpy(clouds),
        torch.from_numpy(lengths),
        torch.from_numpy(present),
        torch.from_numpy(visible),
    )
    expected = reference_visible_chamfer(prediction, clouds, lengths, present, visible)
    np.testing.assert_allclose(found.numpy(), expected, rtol=1e-9, atol=1e-12)
    batch = batch_visible_chamfer(
        *(torch.from_numpy(array) for array in (prediction, clouds, lengths, present, visible))
    )
    assert float(batch) == pytest.approx(np.mean(expected[:3]))  # the frame without truth is left out


def test_a_hidden_predicted_point_is_not_charged_but_an_unmatched_truth_point_pulls() -> None:
    prediction = torch.tensor([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]])
    truth = torch.tensor([[[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]])
    lengths, present = torch.tensor([[2]]), torch.tensor([[True]])
    hidden = torch.tensor([[[True, False]]])  # the far point is out of the view's sight
    assert float(visible_chamfer(prediction, truth, lengths, present, hidden)) == pytest.approx(0.5 * 0.5, abs=1e-5)
    seen = torch.tensor([[[True, True]]])
    assert float(visible_chamfer(prediction, truth, lengths, present, seen)) == pytest.approx(
        0.25 + 0.5 * 5.0, abs=1e-5
    )


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("body")
    config = SimulationConfig("toy", frames=12, sessions=3, image_size=(16, 16), depth_size=(48, 36), max_points=256)
    dataset = simulate(config, root / "toy.h5")
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s03"], val_sessions=["s02"], leakage=False), split)
    return {"root": root, "dataset": dataset, "split": split}


def test_items_carry_each_views_pose_and_mask_and_the_placer_applies_the_scorings_test(toy: dict[str, Any]) -> None:
    data = FrameDataset.from_split(
        toy["dataset"], toy["split"], "train", image_size=16, points_per_view=64, geometry=True
    )
    batch = collate_frames([data[index] for index in range(3)])
    assert batch["view_body"].shape == (3, len(data.views), 4, 4) and len(batch["masks"]) == 3
    placer = Placer(data.view_cameras, data.center, data.scale)
    prediction = batch["clouds"][:, 0].numpy()  # the view's own points: most of them it saw
    seen = placer.visible(prediction, batch["view_body"].numpy(), batch["masks"], batch["present"].numpy())
    millimetres = prediction[1].astype(np.float64) * data.scale + data.center
    camera = data.view_cameras[0]
    expected = visible_points(
        millimetres,
        batch["view_body"][1, 0].numpy(),
        camera.intrinsics,
        batch["masks"][1][0],
        neighbour_spacing(KDTree(millimetres)),
        resolution=camera.resolution,
    )
    np.testing.assert_array_equal(seen[1, 0], expected)
    assert seen[1, 0].mean() > 0.5
    body_view = np.linalg.inv(batch["view_body"][1, 0].numpy())  # the camera's centre and axes in the body frame
    behind_mm = body_view[:3, 3] - (100.0 + np.abs(millimetres[:, :1])) * body_view[:3, 2]
    behind = ((behind_mm - data.center) / data.scale)[None].repeat(3, axis=0)
    assert not placer.visible(behind, batch["view_body"].numpy(), batch["masks"], batch["present"].numpy()).any()


def test_a_body_run_predicts_the_whole_body_as_views_all_and_the_visible_protocol_scores_it(
    toy: dict[str, Any],
) -> None:
    run_dir = toy["root"] / "run"
    run = train(toy["dataset"], toy["split"], run_dir, BODY)
    assert run["model"]["target"] == "body" and run["selection"] == "val"
    assert list(ShapeNetwork(ModelConfig.from_dict(run["model"])).decoders) == ["all"]
    submission = toy["root"] / "pred.h5"
    predict(run_dir, toy["dataset"], toy["split"], submission, points=300)
    with h5py.File(submission) as file:
        assert list(file["views"]) == ["all"]
    result = score_submission(toy["dataset"], toy["split"], submission, toy["root"] / "scores")
    assert result.results["visible_hausdorff_mm"]["count"] == result.results["frames"] > 0


def _copy(toy: dict[str, Any], name: str) -> Path:
    copied = toy["root"] / name
    shutil.copyfile(toy["dataset"], copied)
    return copied


def test_a_frame_with_an_invalid_pose_is_refused_naming_it_before_anything_is_written(toy: dict[str, Any]) -> None:
    dataset = _copy(toy, "invalid-pose.h5")
    with h5py.File(dataset, "r+") as file:
        file["sessions/s01/pose/valid"][0] = False
    run_dir = toy["root"] / "refused"
    with pytest.raises(PlacementError, match=r"/sessions/s01/pose/valid is false for frame s01/000000.*--target views"):
        train(dataset, toy["split"], run_dir, BODY)
    assert not run_dir.exists()
    result = CliRunner().invoke(
        main, ["train", str(dataset), "--split", str(toy["split"]), "-o", str(run_dir), "--target", "body"]
    )
    assert result.exit_code == 1 and len(result.output.strip().splitlines()) == 1 and "pose/valid" in result.output
    assert not run_dir.exists()
    train(
        dataset,
        toy["split"],
        toy["root"] / "views-run",
        TrainConfig(**{**BODY.__dict__, "target": "views", "epochs": 1}),
    )


def test_a_view_stored_without_a_mask_is_refused_for_the_body_target(toy: dict[str, Any]) -> None:
    dataset = _copy(toy, "no-mask.h5")
    strip_view_masks(dataset)
    with pytest.raises(PlacementError, match=r"/sessions/s01/clouds/kinect0 stores no .* frame s01/000000 has a cloud"):
        train(dataset, toy["split"], toy["root"] / "no-mask-run", BODY)


def test_a_view_absent_from_a_whole_session_needs_no_mask_there(toy: dict[str, Any]) -> None:
    dataset = _copy(toy, "absent-view.h5")
    with h5py.File(dataset, "r+") as file:
        group = file["sessions/s01/clouds/kinect0"]
        group["present"][:] = False  # as the writer leaves a view no frame of the session captured
        for name in ("visibility", "pixel_class"):
            if name in group:
                del group[name]
    run = train(dataset, toy["split"], toy["root"] / "absent-view-run", TrainConfig(**{**BODY.__dict__, "epochs": 1}))
    assert run["step"] > 0
