"""The residual body decoder (--model residual): p = g + f(l(g) + c) from the body's rest surface, starting as it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.models import CheckpointError, TrainConfig, load_network, predict, train
from softprop_data.models.bench import bench_network
from softprop_data.models.checkpoint import read_run
from softprop_data.models.decoders import ImprovedFoldingDecoder, ResidualFoldingDecoder
from softprop_data.models.errors import OptionError
from softprop_data.models.network import ModelConfig, ShapeNetwork, count_parameters
from softprop_data.models.predict import prepare_network
from softprop_data.models.prototypes import make_prototype
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

RESIDUAL = TrainConfig(
    model="residual", target="body", steps=4, eval_every=2, batch_size=4, learning_rate=1e-3, image_size=(16, 16),
    latent=32, points=64, device="cpu",
)  # fmt: skip


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("residual")
    config = SimulationConfig("toy", frames=12, sessions=3, image_size=(16, 16), depth_size=(48, 36), max_points=256)
    dataset = simulate(config, root / "toy.h5")
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s03"], val_sessions=["s02"], leakage=False), split)
    run = train(dataset, split, root / "run", RESIDUAL)
    return {"root": root, "dataset": dataset, "split": split, "run_dir": root / "run", "run": run}


def body_network(latent: int = 32) -> ShapeNetwork:
    return ShapeNetwork(ModelConfig("residual", ("kinect0",), 6, latent=latent, prototype="body", target="body"))


def test_the_untrained_residual_network_predicts_the_prototype_points_within_float32_rounding() -> None:
    torch.manual_seed(0)
    network = body_network()
    prototype = torch.randn(300, 3)
    images = torch.rand(3, 6, 16, 16)
    for mode in (True, False):
        network.train(mode)
        with torch.no_grad():
            predicted = network(images, prototype)["all"]
        torch.testing.assert_close(predicted, prototype.expand(3, -1, -1), rtol=0, atol=1e-7)


def test_the_residual_decoder_adds_g_on_the_cached_the_factored_and_the_plain_path() -> None:
    torch.manual_seed(0)
    residual = ResidualFoldingDecoder(latent=64).eval()
    with torch.no_grad():
        for parameter in residual.rest[-1].parameters():
            parameter.normal_()  # a trained last layer: the offset is no longer zero
    improved = ImprovedFoldingDecoder(latent=64).eval()
    improved.load_state_dict(residual.state_dict())
    codes, prototype = torch.randn(2, 64), torch.from_numpy(make_prototype("half-cylinder", 200))
    with torch.no_grad():
        offset = improved.forward_plain(codes, prototype)
        plain, factored = residual.forward_plain(codes, prototype), residual(codes, prototype)
        residual.cache(prototype)
        cached = residual(codes, prototype)
    expected = prototype[None] + offset
    for found in (plain, factored, cached):
        torch.testing.assert_close(found, expected, rtol=1e-5, atol=1e-5)


def test_the_residual_decoder_has_the_improved_decoders_weights() -> None:
    assert count_parameters(ResidualFoldingDecoder()) == count_parameters(ImprovedFoldingDecoder()) == 659_459


def test_residual_picks_the_body_prototype_when_none_is_given_and_refuses_any_other() -> None:
    assert TrainConfig(model="residual", target="body").prototype == "body"
    assert TrainConfig().prototype == "grid" and TrainConfig(target="body").prototype == "grid"
    TrainConfig(model="residual", target="body", prototype="body").check()
    with pytest.raises(OptionError, match="not --prototype grid: leave --prototype out"):
        TrainConfig(model="residual", target="body", prototype="grid").check()
    with pytest.raises(OptionError, match="--model residual needs --target body"):
        TrainConfig(model="residual").check()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--model", "residual"], "--model residual needs --target body"),
        (["--model", "residual", "--target", "body", "--prototype", "grid"], "not --prototype grid"),
        (["--model", "residual", "--target", "body", "--prototype", "half-cylinder"], "not --prototype half-cylinder"),
    ],
    ids=["no-body-target", "grid", "half-cylinder"],
)
def test_the_train_command_refuses_residual_without_the_body_in_one_line_exit_2(
    toy: dict[str, Any], tmp_path: Path, options: list[str], message: str
) -> None:
    run_dir = tmp_path / "run"
    arguments = ["train", str(toy["dataset"]), "--split", str(toy["split"]), "-o", str(run_dir), "--steps", "1"]
    result = CliRunner().invoke(main, [*arguments, *options])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1 and message in result.output
    assert not run_dir.exists()


def test_a_residual_run_validates_at_step_0_before_any_step(toy: dict[str, Any]) -> None:
    run = toy["run"]
    assert [row["step"] for row in run["history"]] == [0, 2, 4]
    first = run["history"][0]
    assert first["train_loss"] is None and first["steps"] == 0 and first["epoch"] == 1
    assert run["model"]["prototype"] == "body" and run["train"]["prototype"] == "body"
    assert read_run(toy["run_dir"])["history"][0]["train_loss"] is None  # run.json reads back
    assert (toy["run_dir"] / "curves.csv").read_text().splitlines()[1].startswith("0,1,,")


def test_best_pt_can_be_the_rest_shaped_network(toy: dict[str, Any], tmp_path: Path) -> None:
    run_dir = tmp_path / "rest"
    # a learning rate of 0.1 throws the first step far from the rest shape, which stays the lowest val loss
    run = train(toy["dataset"], toy["split"], run_dir, replace(RESIDUAL, learning_rate=0.1, steps=1, eval_every=1))
    assert run["best"]["step"] == 0 and run["best"]["val_loss"] < min(row["val_loss"] for row in run["history"][1:])
    network, prototype, _ = prepare_network(run_dir, 100, torch.device("cpu"))
    with torch.no_grad():
        predicted = network(torch.rand(2, network.config.channels, 16, 16), prototype)["all"]
    torch.testing.assert_close(predicted, prototype.expand(2, -1, -1), rtol=0, atol=1e-7)


def test_a_residual_run_predicts_and_benches_its_cached_decoder(toy: dict[str, Any]) -> None:
    submission = toy["root"] / "pred.h5"
    summary = predict(toy["run_dir"], toy["dataset"], toy["split"], submission, points=200, device="cpu")
    assert summary.frames > 0 and summary.points == 200
    network, _, body = load_network(toy["run_dir"])
    rows = bench_network(network, [100], torch.device("cpu"), body=body, min_seconds=0.01)
    assert rows[0].plain_ms_per_frame is not None and rows[0].hz > 0


def test_resuming_a_residual_run_does_not_validate_step_0_again(toy: dict[str, Any], tmp_path: Path) -> None:
    run_dir = tmp_path / "resumed"
    train(toy["dataset"], toy["split"], run_dir, replace(RESIDUAL, steps=2))
    resumed = train(toy["dataset"], toy["split"], run_dir, RESIDUAL, resume=True)
    assert [row["step"] for row in resumed["history"]] == [0, 2, 4]
    weights = [torch.load(folder / "last.pt", weights_only=True)["model"] for folder in (run_dir, toy["run_dir"])]
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])


def test_a_run_json_of_a_residual_model_without_the_body_is_refused(toy: dict[str, Any], tmp_path: Path) -> None:
    for field, value, message in (("target", "views", "model.target is 'views', not body"),
                                  ("prototype", "grid", "model.prototype is 'grid', not body")):  # fmt: skip
        folder = tmp_path / field
        folder.mkdir()
        document = json.loads((toy["run_dir"] / "run.json").read_text())
        document["model"][field] = value
        (folder / "run.json").write_text(json.dumps(document))
        with pytest.raises(CheckpointError, match=message):
            read_run(folder)


def test_a_val_loss_that_is_not_finite_stops_training_in_one_line_and_leaves_no_run(
    toy: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from softprop_data.models import ModelError
    from softprop_data.models.loop import StepLoop

    monkeypatch.setattr(StepLoop, "_validate", lambda self, data: float("nan"))
    with pytest.raises(ModelError, match=r"diverged by step 0 .*val loss nan.*lower the learning rate"):
        train(toy["dataset"], toy["split"], tmp_path / "run", RESIDUAL)
    assert not (tmp_path / "run" / "run.json").exists()
