"""Training by steps is deterministic and resumes exactly: in process, after SIGINT and after SIGKILL.

One tiny dataset (18 frames in 3 sessions: 6 train frames, 3 steps per epoch at batch 2) and one
straight 4-step run serve every test; each other run is compared with it tensor for tensor.
"""

from __future__ import annotations

import csv
import io
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.commands import models as commands_models
from softprop_data.models import CheckpointError, ModelError, TrainConfig, train
from softprop_data.models.curves import curves_png
from softprop_data.models.order import EpochBatches, epoch_order, random_states, restore_random_states
from softprop_data.models.train import Progress, ResumeError
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

BASE = TrainConfig(
    steps=4, batch_size=2, learning_rate=1e-3, image_size=(16, 16), latent=16, points=16, eval_every=2, device="cpu"
)
REPOSITORY = Path(__file__).resolve().parents[2]


def same_tensors(first: dict[str, Any], second: dict[str, Any]) -> bool:
    return first.keys() == second.keys() and all(torch.equal(first[key], second[key]) for key in first)


def last(run_dir: Path) -> dict[str, Any]:
    return torch.load(run_dir / "last.pt", map_location="cpu", weights_only=True)


def without_seconds(history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{key: value for key, value in row.items() if key != "seconds"} for row in history]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("resume")
    config = SimulationConfig("balloon", frames=18, sessions=3, image_size=(16, 16), depth_size=(48, 36), max_points=96)
    dataset = simulate(config, root / "tiny.h5")
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s03"], val_sessions=["s02"], leakage=False), split)
    return {"root": root, "dataset": dataset, "split": split}


@pytest.fixture(scope="module")
def straight(data: dict[str, Path]) -> dict[str, Any]:
    """BASE trained straight to step 4 (last.pt at every step), with the weights it passed at step 1."""
    run_dir, snapshots = data["root"] / "straight", {}

    def keep(state: Progress) -> None:  # called after the step's checkpoint
        if state.step == 1:
            snapshots[state.step] = last(run_dir)["model"]

    run = train(data["dataset"], data["split"], run_dir, replace(BASE, checkpoint_every=1), progress=keep)
    return {"run_dir": run_dir, "run": run, "last": last(run_dir), "snapshots": snapshots}


def test_the_step_counter_is_global_and_validation_runs_every_eval_every_steps(straight: dict[str, Any]) -> None:
    run = straight["run"]
    assert run["steps_per_epoch"] == 3 and run["step"] == 4 and straight["last"]["step"] == 4
    assert [(row["step"], row["epoch"], row["steps"]) for row in run["history"]] == [(2, 1, 2), (4, 2, 2)]
    assert run["selection"] == "val" and all(row["val_chamfer_mm"] is not None for row in run["history"])


def test_the_same_seed_gives_the_same_weights_and_another_seed_others(
    data: dict[str, Path], straight: dict[str, Any]
) -> None:
    other = data["root"] / "other-seed"
    train(data["dataset"], data["split"], other, replace(BASE, steps=1, seed=1))
    assert not same_tensors(last(other)["model"], straight["snapshots"][1])


def test_k_steps_then_resume_to_n_ends_with_the_weights_of_n_straight_steps(
    data: dict[str, Path], straight: dict[str, Any]
) -> None:
    run_dir = data["root"] / "k-then-n"
    first = train(data["dataset"], data["split"], run_dir, replace(BASE, steps=1))
    assert same_tensors(last(run_dir)["model"], straight["snapshots"][1])  # the same seed twice: the same weights
    resumed = train(data["dataset"], data["split"], run_dir, BASE, resume=True)  # from step 1 of 3 in epoch 1
    state = last(run_dir)
    assert same_tensors(state["model"], straight["last"]["model"])
    optimizer, straight_optimizer = state["optimizer"]["state"], straight["last"]["optimizer"]["state"]
    assert all(same_tensors(optimizer[key], straight_optimizer[key]) for key in straight_optimizer)
    assert [row["step"] for row in first["history"]] == [1]  # the end of a call is evaluated too
    assert [row["step"] for row in resumed["history"]] == [1, 2, 4]
    assert without_seconds(resumed["history"])[-1] == without_seconds(straight["run"]["history"])[-1]
    again = train(data["dataset"], data["split"], run_dir, replace(BASE, steps=None), resume=True)  # its own 4
    assert again["step"] == 4 and len(again["history"]) == 3


CHILD = """
import json, os, sys, time
import torch
from softprop_data.models import TrainConfig, train
from softprop_data.models.train import TrainingInterrupted
args = json.loads(sys.argv[1])
torch.set_num_threads(args["threads"])

def wait(state):
    if state.step == args["block_at"]:
        open(args["ready"], "w").close()
        deadline = time.monotonic() + 120
        while not os.path.exists(args["go"]) and time.monotonic() < deadline:
            time.sleep(0.02)

config = TrainConfig.from_dict(args["config"])
try:  # blocks after step 1 until the test has sent SIGINT: saved at step 1, stopped
    train(args["dataset"], args["split"], args["run_dir"], config, progress=wait)
except TrainingInterrupted as stopped:
    print(stopped, file=sys.stderr, flush=True)
args["block_at"], args["ready"] = 2, args["ready"] + "-2"
config = TrainConfig.from_dict({**args["config"], "checkpoint_every": 1})
# resumed from last.pt; blocks after step 2 (mid-epoch) and its checkpoint, until SIGKILL
train(args["dataset"], args["split"], args["run_dir"], config, resume=True, progress=wait)
"""


def _child(data: dict[str, Path], run_dir: Path) -> tuple[subprocess.Popen[str], Path, Path]:
    args = {
        "dataset": str(data["dataset"]),
        "split": str(data["split"]),
        "run_dir": str(run_dir),
        "config": BASE.to_dict(),
        "block_at": 1,
        "ready": str(data["root"] / "child.ready"),
        "go": str(data["root"] / "child.go"),
        "threads": torch.get_num_threads(),
    }
    process = subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps(args)], cwd=REPOSITORY, stderr=subprocess.PIPE, text=True
    )
    return process, Path(args["ready"]), Path(args["go"])


def _wait_for(condition: Any, process: subprocess.Popen[str], what: str) -> None:
    deadline = time.monotonic() + 120
    while not condition():
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise AssertionError(f"the child ended or hung before {what}: {process.communicate()[1]}")
        time.sleep(0.05)


def _run_step(run_dir: Path) -> int:
    try:
        return int(json.loads((run_dir / "run.json").read_text())["step"])
    except (OSError, ValueError, KeyError):
        return -1


def test_a_run_stopped_by_sigint_then_sigkill_mid_epoch_resumes_to_the_weights_of_a_straight_run(
    data: dict[str, Path], straight: dict[str, Any]
) -> None:
    run_dir = data["root"] / "killed"
    process, ready, go = _child(data, run_dir)
    # SIGINT after step 1, which is no checkpoint step: the run saves it and stops with one line
    _wait_for(ready.exists, process, "step 1")
    process.send_signal(signal.SIGINT)
    go.touch()
    _wait_for(lambda: _run_step(run_dir) == 1, process, "the checkpoint of step 1")
    # resumed in the child: SIGKILL once the checkpoint of step 2 (mid-epoch: 3 steps per epoch) is there
    _wait_for(lambda: _run_step(run_dir) >= 2, process, "the checkpoint of step 2")
    process.send_signal(signal.SIGKILL)
    _, errors = process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL
    stopped = f"{run_dir}: interrupted at step 1 of 4; last.pt holds it: continue with --resume"
    assert stopped in errors.splitlines(), errors
    resumed = train(data["dataset"], data["split"], run_dir, BASE, resume=True)
    assert same_tensors(last(run_dir)["model"], straight["last"]["model"])
    assert without_seconds(resumed["history"]) == without_seconds(straight["run"]["history"])
    assert not [path.name for path in run_dir.iterdir() if path.name.endswith(".partial")]


def test_a_fresh_run_that_fails_before_its_first_checkpoint_leaves_no_run_folder(data: dict[str, Path]) -> None:
    def fail(state: Progress) -> None:
        raise RuntimeError("stop here")

    run_dir = data["root"] / "failed"
    with pytest.raises(RuntimeError, match="stop here"):
        train(data["dataset"], data["split"], run_dir, BASE, progress=fail)
    assert not run_dir.exists()


def test_ctrl_c_in_the_train_command_saves_last_pt_exits_130_and_resume_goes_on(
    data: dict[str, Path], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    def interrupt(state: Progress) -> None:
        if state.step == 1:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(commands_models, "_loss_bar", lambda: interrupt)
    run_dir, handler = tmp_path / "run", signal.getsignal(signal.SIGINT)
    options = ["--split", str(data["split"]), "-o", str(run_dir), "--batch-size", "2", "--lr", "0.001"]
    options += ["--image-res", "16", "--latent", "16", "--points", "16", "--device", "cpu", "--steps", "2"]
    stopped = CliRunner().invoke(main, ["train", str(data["dataset"]), *options])
    assert stopped.exit_code == 130, stopped.output
    assert stopped.output.strip() == f"{run_dir}: interrupted at step 1 of 2; last.pt holds it: continue with --resume"
    assert last(run_dir)["step"] == 1 and signal.getsignal(signal.SIGINT) is handler
    both = CliRunner().invoke(
        main, ["train", str(data["dataset"]), *options, "--epochs", "3", "-o", str(tmp_path / "b")]
    )
    assert both.exit_code == 2 and "--epochs or --steps, not both" in both.output
    assert len(both.output.strip().splitlines()) == 1 and not (tmp_path / "b").exists()


def test_the_data_order_comes_from_seed_and_epoch_alone_and_a_resume_skips_batches_unread() -> None:
    batches = EpochBatches(7, 2, seed=5)
    batches.start(3, 0)
    whole = list(batches)
    order = [index for batch in whole for index in batch]
    assert len(whole) == batches.steps_per_epoch == 4 and sorted(order) == list(range(7))
    batches.start(3, 2)
    assert list(batches) == whole[2:] and len(batches) == 2
    assert epoch_order(5, 3, 7).tolist() == order and epoch_order(5, 4, 7).tolist() != order


def test_the_random_states_round_trip_through_a_weights_only_checkpoint(tmp_path: Path) -> None:
    torch.save({"random": random_states()}, tmp_path / "states.pt")
    drawn = (torch.rand(3), np.random.rand(3), random.random())
    restore_random_states(torch.load(tmp_path / "states.pt", weights_only=True)["random"], tmp_path / "states.pt")
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(drawn[0], again[0]) and (drawn[1] == again[1]).all() and drawn[2] == again[2]
    with pytest.raises(CheckpointError, match="random states are damaged"):
        restore_random_states({"torch": "nonsense"}, tmp_path / "states.pt")


# -- refusals: one line naming the file, and the run folder left as it was ------------------------------------


@pytest.fixture
def copied(straight: dict[str, Any], tmp_path: Path) -> Path:
    """The straight run, its checkpoints hard-linked: a damage replaces a file (``_replace``), never writes into it."""
    run_dir = tmp_path / "run"
    shutil.copytree(straight["run_dir"], run_dir, copy_function=os.link)
    return run_dir


def _replace(path: Path, content: bytes) -> None:
    path.unlink()
    path.write_bytes(content)


def _snapshot(run_dir: Path) -> dict[str, tuple[int, int]]:
    return {path.name: (path.stat().st_size, path.stat().st_mtime_ns) for path in sorted(run_dir.iterdir())}


def _edit_run(run_dir: Path, **changes: Any) -> None:
    document = json.loads((run_dir / "run.json").read_text())
    _replace(run_dir / "run.json", json.dumps({**document, **changes}).encode())


class Payload:
    """Unpickling this runs a command: weights_only loading must refuse it before anything runs."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (os.system, (f"touch {self.marker}",))


def _drop_version(run_dir: Path) -> None:
    document = json.loads((run_dir / "run.json").read_text())
    del document["softprop_data_version"]
    _replace(run_dir / "run.json", json.dumps(document).encode())


def _older_format(path: Path) -> None:
    state = torch.load(path, weights_only=True)
    path.unlink()
    torch.save({"model": state["model"], "optimizer": state["optimizer"], "epoch": 1}, path)


@pytest.mark.parametrize(
    ("damage", "error", "message", "names"),
    [
        (lambda run, root: _edit_run(run, dataset_fingerprint="0" * 64), ResumeError, "not the data", "tiny.h5"),
        (
            lambda run, root: _edit_run(run, softprop_data_version="0.0.1"),
            ResumeError,
            "softprop-data 0.0.1",
            "run.json",
        ),
        (lambda run, root: _drop_version(run), ResumeError, "records no version", "run.json"),
        (lambda run, root: _older_format(run / "last.pt"), ResumeError, "older softprop-data", "last.pt"),
        (
            lambda run, root: _replace(run / "last.pt", (run / "last.pt").read_bytes()[:4096]),
            CheckpointError,
            "not a loadable plain state-dict",
            "last.pt",
        ),
        (
            lambda run, root: _replace(run / "last.pt", os.urandom(2048)),
            CheckpointError,
            "not a loadable",
            "last.pt",
        ),
        (
            lambda run, root: _replace(run / "last.pt", pickle.dumps({"model": Payload(root / "ran")}, protocol=2)),
            CheckpointError,
            "not a loadable",
            "last.pt",
        ),
    ],
    ids=["other-data", "other-version", "no-version", "older-last-pt", "truncated", "random-bytes", "reduce-payload"],
)
def test_resume_refuses_with_one_line_and_leaves_the_run_as_it_was(
    data: dict[str, Path], copied: Path, damage: Any, error: type[Exception], message: str, names: str
) -> None:
    damage(copied, copied.parent)
    before = _snapshot(copied)
    with pytest.raises(error, match=message) as caught:
        train(data["dataset"], data["split"], copied, BASE, resume=True)
    assert names in str(caught.value) and "\n" not in str(caught.value)
    assert _snapshot(copied) == before and not (copied.parent / "ran").exists()


def test_resume_refuses_another_split_other_options_and_nothing_to_resume(
    data: dict[str, Path], copied: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other-split.json"
    write_manifest(make_split(data["dataset"], "session", test_sessions=["s02"], leakage=False), other)
    before = _snapshot(copied)
    with pytest.raises(ResumeError, match="not the split"):
        train(data["dataset"], other, copied, BASE, resume=True)
    with pytest.raises(ResumeError, match=r"\(--latent is 16 there, 32 here\); only --epochs, --steps"):
        train(data["dataset"], data["split"], copied, replace(BASE, latent=32), resume=True)
    assert _snapshot(copied) == before
    with pytest.raises(ResumeError, match="nothing to resume"):
        train(data["dataset"], data["split"], tmp_path / "empty", BASE, resume=True)
    assert not (tmp_path / "empty").exists()
    with pytest.raises(ModelError, match="--epochs or --steps, not both"):
        train(data["dataset"], data["split"], tmp_path / "both", replace(BASE, epochs=2))
    assert not (tmp_path / "both").exists()


# -- model selection and learning curves ------------------------------------------------------------------------


def test_best_pt_is_the_lowest_val_loss_and_the_curves_are_in_the_run_folder(straight: dict[str, Any]) -> None:
    run, run_dir = straight["run"], straight["run_dir"]
    lowest = min(run["history"], key=lambda row: row["val_loss"])
    best = torch.load(run_dir / "best.pt", weights_only=True)
    assert run["best"]["step"] == lowest["step"] == best["step"] and run["selection"] == "val"
    text = (run_dir / "curves.csv").read_text()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert text.splitlines()[0] == "step,epoch,train_loss,val_loss,val_chamfer_mm,seconds"
    assert [(row["step"], row["epoch"]) for row in rows] == [("2", "1"), ("4", "2")]
    assert [float(row["val_loss"]) for row in rows] == pytest.approx([row["val_loss"] for row in run["history"]])
    png = (run_dir / "curves.png").read_bytes()
    assert png == curves_png(text) == curves_png(text)  # the same CSV, the same bytes
    image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (432, 720, 3)
    for colour in ((180, 119, 31), (14, 127, 255)):  # the train (blue) and val (orange) lines
        assert (image == colour).all(axis=2).sum() > 20
