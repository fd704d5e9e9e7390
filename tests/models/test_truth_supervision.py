"""Truth supervision (--supervision truth): a whole-body network learns from area samples of each frame's noiseless
truth surface, in the body frame, with the cloud loss's symmetric L2 Chamfer; val selects by the same loss."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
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
from softprop_data.format.reader import open_dataset
from softprop_data.metrics.oracle import sample_surface
from softprop_data.models import CheckpointError, TrainConfig, load_network, train
from softprop_data.models.checkpoint import read_run
from softprop_data.models.data import FrameDataset, collate_frames, make_loader
from softprop_data.models.errors import OptionError
from softprop_data.models.loss import truth_chamfer
from softprop_data.models.placement import PlacementError
from softprop_data.models.resume import ResumeError
from softprop_data.models.train import prototype_points
from softprop_data.models.truth import MissingTruthError, truth_seed
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

TRUTH = TrainConfig(
    target="body", prototype="body", supervision="truth", steps=3, eval_every=3, batch_size=4, learning_rate=1e-3,
    image_size=(16, 16), latent=32, points=64, device="cpu",
)  # fmt: skip


@pytest.fixture(scope="module")
def balloon(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("truth")
    config = SimulationConfig("balloon", frames=12, sessions=3, image_size=(16, 16), depth_size=(48, 36), max_points=96)
    dataset = simulate(config, root / "balloon.h5", truth=True)
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s03"], val_sessions=["s02"], leakage=False), split)
    run = train(dataset, split, root / "run", TRUTH)
    return {"root": root, "dataset": dataset, "split": split, "run_dir": root / "run", "run": run}


def copy_of(balloon: dict[str, Any], name: str) -> Path:
    copied = balloon["root"] / name
    shutil.copyfile(balloon["dataset"], copied)
    return copied


def cli_train(balloon: dict[str, Any], dataset: Path, run_dir: Path, *options: str) -> Any:
    arguments = ["train", str(dataset), "--split", str(balloon["split"]), "-o", str(run_dir), "--steps", "1"]
    return CliRunner().invoke(main, [*arguments, "--image-res", "16", "--latent", "32", "--points", "32", *options])


def test_items_carry_area_samples_of_the_frames_truth_drawn_from_seed_epoch_and_uid(balloon: dict[str, Any]) -> None:
    options: dict[str, Any] = {"image_size": 16, "points_per_view": 50, "seed": 7, "truth": True, "clouds": False}
    data = FrameDataset.from_split(balloon["dataset"], balloon["split"], "train", **options)
    data.set_epoch(3)
    item = data[1]
    with open_dataset(balloon["dataset"]) as dataset:
        vertices, faces = dataset.truth(dataset.index_of(item["frame_uid"])), dataset.body.rest_faces
    expected = (sample_surface(vertices, faces, 50, truth_seed(7 + 3, item["frame_uid"])) - data.center) / data.scale
    np.testing.assert_allclose(item["truth"].numpy(), expected, rtol=0, atol=1e-6)
    assert item["truth"].dtype == torch.float32 and item["truth"].shape == (50, 3)
    uncached = FrameDataset.from_split(balloon["dataset"], balloon["split"], "train", **options, cache_bytes=0)
    uncached.set_epoch(3)
    assert torch.equal(uncached[1]["truth"], item["truth"])  # the same with or without the cache
    data.set_epoch(4)
    assert not torch.equal(data[1]["truth"], item["truth"])  # another epoch, other samples
    assert collate_frames([data[0], data[1]])["truth"].shape == (2, 50, 3)


def test_the_truth_loss_is_the_symmetric_l2_chamfer_of_the_cloud_loss() -> None:
    generator = np.random.default_rng(0)
    prediction, truth = generator.normal(size=(3, 40, 3)), generator.normal(size=(3, 25, 3))
    found = truth_chamfer(torch.from_numpy(prediction), torch.from_numpy(truth))
    expected = [
        0.5 * cdist(p, t).min(axis=1).mean() + 0.5 * cdist(t, p).min(axis=1).mean()
        for p, t in zip(prediction, truth, strict=True)
    ]
    assert float(found) == pytest.approx(np.mean(expected), rel=1e-9)


def test_a_truth_run_records_its_supervision_and_selects_by_the_truth_loss_on_val(balloon: dict[str, Any]) -> None:
    run = balloon["run"]
    assert run["train"]["supervision"] == "truth" and run["selection"] == "val"
    network, _, body = load_network(balloon["run_dir"], "last")
    network.eval()
    prototype = prototype_points("body", TRUTH.points, body)
    val = FrameDataset.from_split(
        balloon["dataset"], balloon["split"], "val", image_size=16, points_per_view=64, truth=True, clouds=False
    )
    with torch.no_grad():
        losses = [
            float(truth_chamfer(network(batch["images"], prototype)["all"], batch["truth"]))
            for batch in make_loader(val, batch_size=TRUTH.batch_size)
        ]
    assert run["history"][-1]["val_loss"] == pytest.approx(np.mean(losses), rel=1e-5)
    assert run["history"][-1]["val_chamfer_mm"] == pytest.approx(np.mean(losses) * val.scale, rel=1e-5)


def test_truth_supervision_needs_no_view_mask(balloon: dict[str, Any]) -> None:
    dataset = copy_of(balloon, "no-mask.h5")
    strip_view_masks(dataset)
    with pytest.raises(PlacementError, match="stores no pixel_class or visibility mask"):
        train(dataset, balloon["split"], balloon["root"] / "placed", replace(TRUTH, supervision="clouds", steps=1))
    run = train(dataset, balloon["split"], balloon["root"] / "unplaced", replace(TRUTH, steps=1))
    assert run["step"] == 1


def test_truth_supervision_without_the_body_target_is_a_usage_error(balloon: dict[str, Any], tmp_path: Path) -> None:
    with pytest.raises(OptionError, match="--supervision truth needs --target body"):
        TrainConfig(supervision="truth").check()
    result = cli_train(balloon, balloon["dataset"], tmp_path / "run", "--supervision", "truth")
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert "--supervision truth needs --target body" in result.output and not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda file: file["sessions/s01"].pop("truth"), r"/sessions/s01/truth is absent, but frame s01/000000"),
        (
            lambda file: file["sessions/s02/truth/present"].__setitem__(3, False),
            r"/sessions/s02/truth/present is false for frame s02/000003",
        ),
    ],
    ids=["no-truth-group", "frame-held-out"],
)
def test_frames_without_truth_are_refused_in_one_line_naming_the_hdf5_path_exit_2(
    balloon: dict[str, Any], tmp_path: Path, damage: Any, message: str
) -> None:
    dataset = copy_of(balloon, f"{tmp_path.name}.h5")
    with h5py.File(dataset, "r+") as file:
        damage(file)
    with pytest.raises(MissingTruthError, match=message):
        train(dataset, balloon["split"], tmp_path / "api", TRUTH)
    result = cli_train(balloon, dataset, tmp_path / "run", "--target", "body", "--supervision", "truth")
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1 and str(dataset) in result.output
    assert "--supervision clouds" in result.output and not (tmp_path / "run").exists()


def test_a_dataset_simulated_without_truth_is_refused(tmp_path: Path) -> None:
    config = SimulationConfig("balloon", frames=12, sessions=3, image_size=(16, 16), depth_size=(48, 36), max_points=64)
    dataset = simulate(config, tmp_path / "plain.h5")
    split = tmp_path / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s03"], val_sessions=["s02"], leakage=False), split)
    with pytest.raises(MissingTruthError, match=r"plain.h5: /sessions/s01/truth is absent"):
        train(dataset, split, tmp_path / "run", TRUTH)


def test_resume_refuses_a_change_of_supervision_and_older_runs_read_as_clouds(
    balloon: dict[str, Any], tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(balloon["run_dir"], run_dir)
    with pytest.raises(ResumeError, match=r"--supervision is 'truth' there, 'clouds' here"):
        train(balloon["dataset"], balloon["split"], run_dir, replace(TRUTH, supervision="clouds", steps=4), resume=True)
    older = {key: value for key, value in TRUTH.to_dict().items() if key != "supervision"}
    assert TrainConfig.from_dict(older).supervision == "clouds"


def test_a_run_json_with_an_unknown_supervision_is_refused(balloon: dict[str, Any], tmp_path: Path) -> None:
    document = json.loads((balloon["run_dir"] / "run.json").read_text())
    document["train"]["supervision"] = "both"
    (tmp_path / "run.json").write_text(json.dumps(document))
    with pytest.raises(CheckpointError, match=r"train\.supervision is 'both', not one of clouds, truth"):
        read_run(tmp_path)
