"""Training, checkpoints, prediction and the model commands, on a tiny dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.models import CheckpointError, ModelError, TrainConfig, load_network, predict, train
from softprop_data.models.data import FrameDataset, collate_frames
from softprop_data.models.network import ModelConfig, ShapeNetwork
from softprop_data.models.train import _batch_loss, prototype_points
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

TINY = TrainConfig(epochs=3, batch_size=4, learning_rate=1e-3, image_size=(16, 16), latent=32, points=32)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("models")
    config = SimulationConfig(
        "balloon", frames=16, sessions=2, image_size=(16, 16), depth_size=(48, 36), max_points=256
    )
    dataset = simulate(config, root / "tiny.h5")
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s02"], leakage=False), split)
    run = train(dataset, split, root / "run", TINY)
    return {"root": root, "dataset": dataset, "split": split, "run_dir": root / "run", "run": run}


def test_the_encoder_projects_to_the_latent_unless_it_is_resnets_own_512() -> None:
    assert not TrainConfig().project and TrainConfig(latent=64).project
    assert TrainConfig(latent=512, project=True).project and not TrainConfig(latent=64, project=False).project
    assert TrainConfig.from_dict(TrainConfig(latent=64).to_dict()) == TrainConfig(latent=64)


def test_a_few_training_steps_reduce_the_loss(tiny: dict[str, Any]) -> None:
    data = FrameDataset.from_split(tiny["dataset"], tiny["split"], "train", image_size=16, points_per_view=64)
    batch = collate_frames([data[index] for index in range(4)])
    torch.manual_seed(0)
    network = ShapeNetwork(ModelConfig("deepsoro", tuple(data.views), data.channels, latent=32))
    prototype = prototype_points("grid", 64, None)
    optimizer = torch.optim.Adam(network.parameters(), lr=1e-3)
    losses = []
    for _ in range(12):
        loss = _batch_loss(network, batch, prototype, torch.device("cpu"))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.7 * losses[0]


def test_training_records_every_epoch_and_keeps_the_best(tiny: dict[str, Any]) -> None:
    history = tiny["run"]["history"]
    assert [record["epoch"] for record in history] == list(range(1, TINY.epochs + 1))
    best = min(history, key=lambda record: record["val_loss"])
    assert tiny["run"]["best"]["epoch"] == best["epoch"]
    assert (tiny["run_dir"] / "best.pt").exists() and (tiny["run_dir"] / "last.pt").exists()


def test_without_a_val_part_best_pt_falls_back_to_the_training_loss_and_says_so(tiny: dict[str, Any]) -> None:
    run = tiny["run"]
    assert run["selection"] == "train" and run["training"]["val_part"] is None
    assert all(record["val_loss"] == record["train_loss"] for record in run["history"])
    rows = (tiny["run_dir"] / "curves.csv").read_text().splitlines()[1:]
    assert len(rows) == TINY.epochs and all(row.split(",")[3] == "" for row in rows)  # no val column to draw


def test_a_run_written_before_steps_still_reads_but_is_not_resumed(tiny: dict[str, Any], tmp_path: Path) -> None:
    run_dir = copy_run(tiny, tmp_path / "old")
    document = json.loads((run_dir / "run.json").read_text())
    for key in ("softprop_data_version", "step", "steps_per_epoch", "selection", "environments"):
        document.pop(key)
    document["schema_version"] = "1.0.0"
    document["history"] = [{key: value for key, value in row.items() if key != "step"} for row in document["history"]]
    document["best"].pop("step")
    (run_dir / "run.json").write_text(json.dumps(document))
    run = load_network(run_dir).run
    assert run["history"][0]["epoch"] == 1 and "step" not in run["history"][0]
    with pytest.raises(ModelError, match="records no version"):
        train(tiny["dataset"], tiny["split"], run_dir, TINY, resume=True)


def test_a_checkpoint_round_trip_gives_the_same_network(tiny: dict[str, Any]) -> None:
    network, run, _ = load_network(tiny["run_dir"], "last")
    saved = torch.load(tiny["run_dir"] / "last.pt", weights_only=True)["model"]
    for key, value in network.state_dict().items():
        torch.testing.assert_close(value, saved[key])
    assert run["best"]["epoch"] >= 1 and run["dataset_fingerprint"]


def test_resume_continues_from_the_last_epoch(tiny: dict[str, Any], tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    train(tiny["dataset"], tiny["split"], run_dir, TrainConfig(**{**TINY.__dict__, "epochs": 1}))
    resumed = train(tiny["dataset"], tiny["split"], run_dir, TrainConfig(**{**TINY.__dict__, "epochs": 2}), resume=True)
    assert [record["epoch"] for record in resumed["history"]] == [1, 2]
    with pytest.raises(ModelError, match="already holds a run"):
        train(tiny["dataset"], tiny["split"], run_dir, TINY)
    with pytest.raises(ModelError, match="only --epochs, --steps"):
        train(tiny["dataset"], tiny["split"], run_dir, TrainConfig(**{**TINY.__dict__, "latent": 64}), resume=True)


def test_predict_writes_a_submission_that_score_accepts(tiny: dict[str, Any]) -> None:
    submission = tiny["root"] / "pred.h5"
    summary = predict(tiny["run_dir"], tiny["dataset"], tiny["split"], submission, points=100)
    assert summary.frames == 8 and summary.runtime_ms_per_frame > 0
    result = score_submission(tiny["dataset"], tiny["split"], submission, tiny["root"] / "scores")
    assert result.results["frames"] == 8 and result.results["hausdorff_mm"]["mean"] > 0


def copy_run(tiny: dict[str, Any], destination: Path) -> Path:
    destination.mkdir()
    for name in ("run.json", "best.pt", "last.pt"):
        (destination / name).write_bytes((tiny["run_dir"] / name).read_bytes())
    return destination


class Payload:
    """Any object that is not a plain container: weights_only loading must refuse it."""


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda path: path.write_bytes(path.read_bytes()[:100]), "not a loadable plain state-dict"),
        (lambda path: torch.save({"model": {"x": Payload()}}, path), "not a loadable plain state-dict"),
        (lambda path: torch.save({"weights": {}}, path), "not a softprop-data checkpoint"),
        (lambda path: torch.save({"model": {"encoder.conv1.weight": torch.zeros(1)}}, path), "do not fit the network"),
    ],
    ids=["truncated", "arbitrary-object", "foreign-dict", "wrong-shapes"],
)
def test_a_corrupt_or_foreign_checkpoint_gives_a_clear_error(
    tiny: dict[str, Any], tmp_path: Path, damage: Any, message: str
) -> None:
    run_dir = copy_run(tiny, tmp_path / "run")
    damage(run_dir / "best.pt")
    with pytest.raises(CheckpointError, match=message) as caught:
        load_network(run_dir)
    assert str(run_dir / "best.pt") in str(caught.value)


def test_the_commands_train_predict_and_bench(tiny: dict[str, Any], tmp_path: Path) -> None:
    runner, dataset, split = CliRunner(), str(tiny["dataset"]), str(tiny["split"])
    run_dir = tmp_path / "cli-run"
    args = ["--epochs", "1", "--image-res", "16", "--latent", "32", "--points", "16", "--batch-size", "4"]
    trained = runner.invoke(main, ["train", dataset, "--split", split, "-o", str(run_dir), *args])
    assert trained.exit_code == 0, trained.output
    assert "weights" in trained.output and "KNN would store" in trained.output
    assert "best.pt at step 2 (lowest train loss: the split has no val part)" in trained.output
    submission = tmp_path / "pred.h5"
    predicted = runner.invoke(
        main, ["predict", str(run_dir), dataset, "--split", split, "-o", str(submission), "--points", "64", "--json"]
    )
    assert predicted.exit_code == 0, predicted.output
    assert json.loads(predicted.output)["frames"] == 8
    refused = runner.invoke(main, ["predict", str(run_dir), dataset, "--split", split, "-o", str(submission)])
    assert refused.exit_code == 2 and "pass --overwrite" in refused.output
    benched = runner.invoke(main, ["bench", str(run_dir), "--points", "100,400", "--seconds", "0.1", "--json"])
    assert benched.exit_code == 0, benched.output
    rows = json.loads(benched.output)["rows"]
    assert [row["points"] for row in rows] == [100, 400] and all(row["hz"] > 0 for row in rows)
    again = runner.invoke(main, ["train", dataset, "--split", split, "-o", str(run_dir), *args])
    assert again.exit_code == 1 and "--resume" in again.output
    bad = runner.invoke(main, ["bench", str(run_dir), "--points", "ten"])
    assert bad.exit_code == 2


def test_ablate_trains_and_scores_one_run_per_setting_and_resumes(tiny: dict[str, Any], tmp_path: Path) -> None:
    from softprop_data.models import ablate

    base = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    rows = ablate(tiny["dataset"], tiny["split"], tmp_path, base, resolutions=[16], latents=[8], points=64)
    assert [(row["table"], row["setting"]) for row in rows] == [("image_res", "16x16"), ("latent", "8")]
    assert all(row["hausdorff_mean_mm"] > 0 and row["epochs"] == 1 for row in rows)
    stored = json.loads((tmp_path / "ablate.json").read_text())
    assert stored["rows"] == json.loads(json.dumps(rows))
    again = ablate(tiny["dataset"], tiny["split"], tmp_path, base, resolutions=[16], latents=[8], points=64)
    assert [row["epochs"] for row in again] == [1, 1]  # resumed: nothing trained twice
    with pytest.raises(ModelError, match="at least one"):
        ablate(tiny["dataset"], tiny["split"], tmp_path, base)


def test_the_ablate_command_trains_every_setting_for_the_same_steps(tiny: dict[str, Any], tmp_path: Path) -> None:
    data = ["ablate", str(tiny["dataset"]), "--split", str(tiny["split"])]
    args = ["--steps", "3", "--image-res", "16", "--latent", "8", "--points", "16", "--batch-size", "4"]
    args += ["--predict-points", "32"]
    ablated = CliRunner().invoke(main, [*data, "-o", str(tmp_path), *args, "--json"])
    assert ablated.exit_code == 0, ablated.output
    assert [row["steps"] for row in json.loads(ablated.stdout)] == [3, 3]
    both = CliRunner().invoke(main, [*data, "-o", str(tmp_path / "b"), *args, "--epochs", "2"])
    assert both.exit_code == 2 and "--epochs or --steps" in both.output


def test_a_ctrl_c_that_stops_train_at_once_says_whether_the_run_folder_keeps_a_checkpoint(
    tiny: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    training = sys.modules["softprop_data.models.train"]  # the package's own ``train`` shadows the module's name

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt  # what the loop's handler raises on a second SIGINT

    monkeypatch.setattr(training, "train", interrupted)
    arguments = ["train", str(tiny["dataset"]), "--split", str(tiny["split"]), "-o", str(tmp_path / "run")]
    before = CliRunner().invoke(main, arguments)  # before the first checkpoint
    assert before.exit_code == 130 and "before the first checkpoint; nothing was written" in before.output
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "training_frames.json").write_text("{}")
    early = CliRunner().invoke(main, arguments)  # between the first save's frame list and its last.pt
    assert early.exit_code == 130 and "training_frames.json stay, but no last.pt to resume from" in early.output
    (tmp_path / "run" / "last.pt").write_bytes(b"a checkpoint")
    after = CliRunner().invoke(main, arguments)
    assert after.exit_code == 130
    assert "last.pt stands" in after.output and "the same train command and --resume" in after.output
    assert "nothing was written" not in after.output


@pytest.mark.slow
@pytest.mark.parametrize("workers", [0, 1])
def test_train_opens_the_dataset_once_and_no_open_handle_reaches_the_workers(
    tiny: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    """The resume check, both parts, the body prototype and the KNN count read through one handle; with workers,
    it is closed before they start, and validation (in this process) opens the file once more after them."""
    from softprop_data.format.reader import SoftPropDataset
    from softprop_data.models.loop import StepLoop

    split = tmp_path / "split.json"
    write_manifest(make_split(tiny["dataset"], "random", ratio=(2.0, 1.0), val_ratio=0.25, leakage=False), split)
    opened: list[SoftPropDataset] = []
    open_at_workers_start: list[bool] = []
    real_init, real_epoch = SoftPropDataset.__init__, StepLoop._epoch

    def counted(self: SoftPropDataset, path: Path, file: Any) -> None:
        real_init(self, path, file)
        if path == tiny["dataset"]:
            opened.append(self)

    def epoch(self: StepLoop, interrupts: Any) -> bool:
        open_at_workers_start.append(any(dataset.file.id.valid for dataset in opened))
        return real_epoch(self, interrupts)

    monkeypatch.setattr(SoftPropDataset, "__init__", counted)
    monkeypatch.setattr(StepLoop, "_epoch", epoch)
    config = TrainConfig(**{**TINY.__dict__, "epochs": None, "steps": 2, "prototype": "body", "workers": workers})
    train(tiny["dataset"], split, tmp_path / "run", config)
    assert len(opened) == 1 + workers  # with a worker, validation reopens it here once the worker runs
    assert set(open_at_workers_start) == {workers == 0}  # shared without workers, closed before they fork
    opened.clear()
    resumed = train(
        tiny["dataset"], split, tmp_path / "run", TrainConfig(**{**config.__dict__, "steps": 3}), resume=True
    )
    assert resumed["step"] == 3 and len(opened) == 1 + workers
    assert not any(dataset.file.id.valid for dataset in opened)  # and it is closed at the end
