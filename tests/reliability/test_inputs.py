"""Inputs that other commands used to trust: run folders, split manifests, dataset headers, submissions.

Every refusal goes through ``refused`` (exit code, one line naming the path and the field, inputs
byte-identical); a success checks what was written (the submission's ``training_split_sha256``).
Training is tiny: one epoch on 16x16 images of a 12-frame simulated dataset.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from builders import write_dataset
from reliability.refusal import refused, run_cli

from softprop_data.format import open_dataset, validate
from softprop_data.models import TrainConfig, train
from softprop_data.scoring import SubmissionInfo, SubmissionWriter, open_submission
from softprop_data.scoring.submission import ALL_VIEWS
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, manifest_sha256, write_manifest

TINY = TrainConfig(epochs=1, batch_size=4, learning_rate=1e-3, image_size=(16, 16), latent=16, points=16)


# -- a trained run ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A run trained on the train part of a random split with a val part; a session split of the same data."""
    root = tmp_path_factory.mktemp("inputs")
    config = SimulationConfig(
        "balloon", frames=12, sessions=2, image_size=(16, 16), depth_size=(32, 24), max_points=128
    )
    dataset = simulate(config, root / "data.h5")
    split = root / "random.json"
    write_manifest(make_split(dataset, "random", ratio=(2.0, 1.0), val_ratio=0.25, leakage=False), split)
    other = root / "session.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s02"], leakage=False), other)
    run_dir = root / "run"
    train(dataset, split, run_dir, TINY)
    parts = json.loads(split.read_text())["parts"]
    return {"root": root, "dataset": dataset, "split": split, "other": other, "run": run_dir, "parts": parts}


def _predict(trained: dict[str, Any], output: Path, *extra: str | Path, run: Path | None = None) -> list[str | Path]:
    return ["predict", run or trained["run"], trained["dataset"], "-o", output, "--points", "8", *extra]


def _light_run(trained: dict[str, Any], tmp_path: Path) -> Path:
    """A copy of the run folder without its checkpoints: every refusal here comes before they are read."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("run.json", "training_frames.json"):
        shutil.copy(trained["run"] / name, run / name)
    (run / "best.pt").write_bytes(b"not read")
    return run


def _inputs(trained: dict[str, Any]) -> list[Path]:
    return [trained["run"], trained["dataset"], trained["split"], trained["other"]]


def test_a_run_records_its_split_part_and_the_frames_it_trained_on(trained: dict[str, Any]) -> None:
    run = json.loads((trained["run"] / "run.json").read_text())
    assert run["split_sha256"] == manifest_sha256(trained["split"])
    assert run["training"]["part"] == "train" and run["training"]["val_part"] == "val"
    frames = json.loads((trained["run"] / run["training"]["frame_uids_file"]).read_text())
    assert frames["frame_uids"] == trained["parts"]["train"]["frame_uids"]
    assert run["training"]["frames"] == len(frames["frame_uids"])


def test_predict_on_the_val_and_test_parts_of_the_training_split_is_allowed_and_cites_it(
    trained: dict[str, Any], tmp_path: Path
) -> None:
    for part in ("val", "test"):
        output = tmp_path / f"{part}.h5"
        result = run_cli(_predict(trained, output, "--split", trained["split"], "--part", part))
        assert result.exit_code == 0, result.output
        with open_submission(output) as submission:
            assert submission.training_split_sha256 == manifest_sha256(trained["split"])
            assert sorted(submission.frame_uids) == trained["parts"][part]["frame_uids"]


def test_a_submission_without_a_training_split_reads_as_none(tmp_path: Path) -> None:
    path = tmp_path / "plain.h5"
    with SubmissionWriter(path, SubmissionInfo("m", "f" * 64, "a" * 64), [ALL_VIEWS]) as writer:
        writer.add("s01/000000", {ALL_VIEWS: np.ones((2, 3))})
    with open_submission(path) as submission:
        assert submission.training_split_sha256 is None


def test_predict_refuses_a_part_of_another_split_that_holds_frames_the_run_trained_on(
    trained: dict[str, Any], tmp_path: Path
) -> None:
    trained_on = set(trained["parts"]["train"]["frame_uids"])
    test_part = json.loads(trained["other"].read_text())["parts"]["test"]["frame_uids"]
    first = next(uid for uid in test_part if uid in trained_on)
    output = tmp_path / "leak.h5"
    line = refused(
        _predict(trained, output, "--split", trained["other"]),
        exit_code=1,
        names=[trained["run"], trained["other"], first],
        inputs=_inputs(trained),
    )
    assert "trained on" in line and not output.exists()


def test_predict_refuses_the_train_part_of_its_own_split(trained: dict[str, Any], tmp_path: Path) -> None:
    first = trained["parts"]["train"]["frame_uids"][0]
    refused(
        _predict(trained, tmp_path / "train.h5", "--split", trained["split"], "--part", "train"),
        exit_code=1,
        names=[trained["run"], trained["split"], first],
        inputs=_inputs(trained),
    )


@pytest.mark.parametrize("target", ["run.json", "best.pt", "dataset", "split"])
def test_predict_refuses_to_write_over_one_of_its_inputs(trained: dict[str, Any], tmp_path: Path, target: str) -> None:
    run = _light_run(trained, tmp_path)
    dataset, split = tmp_path / "data.h5", tmp_path / "split.json"
    shutil.copy(trained["dataset"], dataset)
    shutil.copy(trained["split"], split)
    output = {"run.json": run / "run.json", "best.pt": run / "best.pt", "dataset": dataset, "split": split}[target]
    args = ["predict", run, dataset, "--split", split, "-o", output, "--overwrite", "--points", "8"]
    refused(args, exit_code=2, names=[output], inputs=[run, dataset, split])


def test_train_refuses_a_run_folder_whose_files_would_replace_its_split(
    trained: dict[str, Any], tmp_path: Path
) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    split = folder / "run.json"
    shutil.copy(trained["split"], split)
    args = ["train", trained["dataset"], "--split", split, "-o", folder, "--epochs", "1", "--image-res", "16"]
    refused(args, exit_code=2, names=[split], inputs=[folder, trained["dataset"]])


# -- run.json: every number in its range -------------------------------------------------------


def _edit(field: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(run: dict[str, Any]) -> None:
        section, key = field.split(".")
        run[section][key] = value

    return edit


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("model.latent", 1e12),
        ("model.latent", 10**12),
        ("model.latent", -1),
        ("model.image_size", [100_000, 100_000]),
        ("model.model", "transformer"),
        ("model.views", ["../x"]),
        ("model.channels", True),
        ("normalization.scale", float("nan")),
        ("train.batch_size", 10**9),
    ],
    ids=[
        "latent-1e12",
        "latent-int-1e12",
        "latent-negative",
        "image-100000",
        "unknown-model",
        "view-path",
        "bool",
        "nan-scale",
        "batch",
    ],
)
def test_predict_refuses_a_run_json_field_out_of_its_range_naming_it(
    trained: dict[str, Any], tmp_path: Path, field: str, value: Any
) -> None:
    run = _light_run(trained, tmp_path)
    document = json.loads((run / "run.json").read_text())
    _edit(field, value)(document)
    (run / "run.json").write_text(json.dumps(document))
    started = time.monotonic()
    refused(
        _predict(trained, tmp_path / "out.h5", "--split", trained["split"], run=run),
        exit_code=1,
        names=[run / "run.json", field],
        inputs=[run],
    )
    assert time.monotonic() - started < 10  # refused before anything was allocated


def test_bench_refuses_an_unknown_model_in_run_json(trained: dict[str, Any], tmp_path: Path) -> None:
    run = _light_run(trained, tmp_path)
    document = json.loads((run / "run.json").read_text())
    document["model"]["model"] = "transformer"
    (run / "run.json").write_text(json.dumps(document))
    refused(["bench", run, "--points", "16"], exit_code=1, names=[run / "run.json", "model.model"], inputs=[run])


def test_a_deeply_nested_run_json_is_one_line(trained: dict[str, Any], tmp_path: Path) -> None:
    run = _light_run(trained, tmp_path)
    (run / "run.json").write_text("[" * 100_000)
    refused(
        _predict(trained, tmp_path / "out.h5", "--split", trained["split"], run=run),
        exit_code=1,
        names=[run / "run.json"],
        inputs=[run],
    )


def test_a_run_json_that_is_a_fifo_is_refused_not_waited_on(trained: dict[str, Any], tmp_path: Path) -> None:
    run = _light_run(trained, tmp_path)
    (run / "run.json").unlink()
    os.mkfifo(run / "run.json")
    refused(
        _predict(trained, tmp_path / "out.h5", "--split", trained["split"], run=run),
        exit_code=1,
        names=[run / "run.json", "not a regular file"],
        inputs=[],
    )


def test_train_refuses_options_outside_the_run_json_ranges_as_bad_usage(
    trained: dict[str, Any], tmp_path: Path
) -> None:
    args = ["train", trained["dataset"], "--split", trained["split"], "-o", tmp_path / "run", "--latent", "100000"]
    refused(args, exit_code=2, names=["--latent"], inputs=[trained["dataset"], trained["split"]])
    assert not (tmp_path / "run").exists()


# -- split manifests ---------------------------------------------------------------------------


def test_split_show_refuses_dev_zero_a_fifo_and_a_huge_sparse_file_quickly(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    sparse = tmp_path / "huge.json"
    with open(sparse, "wb") as handle:
        handle.truncate(4 * 1024**3)
    for path in (Path("/dev/zero"), fifo, sparse):
        started = time.monotonic()
        refused(["split", "show", path], exit_code=1, names=[path], inputs=[])
        assert time.monotonic() - started < 5
    assert sparse.stat().st_size == 4 * 1024**3


@pytest.fixture
def manifest(dataset_path: Path, tmp_path: Path) -> Path:
    path = tmp_path / "split.json"
    write_manifest(make_split(dataset_path, "session", test_sessions=["s02"], leakage=False), path)
    return path


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda document: document.update(method="../../etc/evil"), "method"),
        (lambda document: document["parts"].update({"🙂/../x": document["parts"].pop("test")}), "parts"),
        (lambda document: document["parts"]["train"]["frame_uids"].append("../../x"), "parts.train.frame_uids"),
        (lambda document: document["parts"]["test"].update(sessions=[7]), "parts.test.sessions"),
        (lambda document: document.update(seed=10**30), "seed"),
        (lambda document: document.update(seed=True), "seed"),
        (lambda document: document["parameters"].update(fold=-1), "parameters.fold"),
        (lambda document: document.update(dataset_fingerprint="../x"), "dataset_fingerprint"),
        (lambda document: document.update(counts={"train": -5}), "counts.train"),
    ],
    ids=[
        "method-path",
        "part-path",
        "uid-path",
        "session-type",
        "seed-huge",
        "seed-bool",
        "fold",
        "fingerprint",
        "count",
    ],
)
def test_split_show_refuses_a_manifest_field_out_of_its_range_naming_it(
    manifest: Path, edit: Callable[[dict[str, Any]], None], field: str
) -> None:
    document = json.loads(manifest.read_text())
    edit(document)
    manifest.write_text(json.dumps(document))
    refused(["split", "show", manifest], exit_code=1, names=[manifest, field], inputs=[manifest])


def test_a_deeply_nested_manifest_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "split.json"
    path.write_text("[" * 100_000)
    refused(["split", "show", path], exit_code=1, names=[path, "nested"], inputs=[path])


def test_split_refuses_a_dataset_with_a_duplicate_frame_uid_naming_it(dataset_path: Path, tmp_path: Path) -> None:
    with h5py.File(dataset_path, "r+") as file:
        file["sessions/s02/frame_uid"][0] = "s01/000000"
    output = tmp_path / "split.json"
    refused(
        ["split", dataset_path, "--method", "random", "-o", output],
        exit_code=1,
        names=[dataset_path, "s01/000000"],
        inputs=[dataset_path],
    )
    assert not output.exists()


# -- dataset headers: what validate refuses, score and show refuse --------------------------------


@pytest.fixture
def scored(dataset_path: Path, manifest: Path, tmp_path: Path) -> dict[str, Path]:
    """The two-session dataset, its session split (test: s02) and the ground truth as a submission."""
    submission = tmp_path / "truth.h5"
    with open_dataset(dataset_path) as data:
        info = SubmissionInfo("ground-truth", data.fingerprint, manifest_sha256(manifest))
        with SubmissionWriter(submission, info, [ALL_VIEWS]) as writer:
            for uid in json.loads(manifest.read_text())["parts"]["test"]["frame_uids"]:
                cloud = data.cloud("kinect0", data.index_of(uid))
                assert cloud is not None
                writer.add(uid, {ALL_VIEWS: cloud})
    return {"dataset": dataset_path, "split": manifest, "submission": submission, "root": tmp_path}


def _set(member: str, index: tuple[int, ...], value: float) -> Callable[[h5py.File], None]:
    def damage(file: h5py.File) -> None:
        data = np.asarray(file[member][()])
        data[index] = value
        file[member][...] = data

    return damage


HEADER_DAMAGE = {
    "nan-view-intrinsics": ("/cameras/external/kinect0/intrinsics", (0, 0), np.nan),
    "inf-camera-intrinsics": ("/cameras/internal/cam1/intrinsics", (1, 2), np.inf),
    "zero-focal-length": ("/cameras/external/kinect1/intrinsics", (0, 0), 0.0),
    "nan-extrinsics": ("/cameras/external/kinect0/extrinsics", (0, 3), np.nan),
    "nan-normalisation-scale": ("/normalization/scale", (), np.nan),
}


@pytest.mark.parametrize("damage", list(HEADER_DAMAGE))
def test_score_and_show_refuse_the_header_values_validate_refuses(scored: dict[str, Path], damage: str) -> None:
    member, index, value = HEADER_DAMAGE[damage]
    with h5py.File(scored["dataset"], "r+") as file:
        _set(member, index, value)(file)
    assert any(problem.location == member for problem in validate(scored["dataset"], check_fingerprint=False))
    inputs = [scored["dataset"], scored["split"], scored["submission"]]
    score = ["score", scored["dataset"], "--split", scored["split"], "--submission", scored["submission"]]
    refused([*score, "-o", scored["root"] / "scores"], exit_code=1, names=[scored["dataset"], member], inputs=inputs)
    show = ["show", scored["dataset"], "--frame", "s02/000000", "-o", scored["root"] / "frame.png"]
    refused(show, exit_code=1, names=[scored["dataset"], member], inputs=inputs)
    assert not (scored["root"] / "scores").exists() and not (scored["root"] / "frame.png").exists()


def test_score_names_the_file_and_frame_of_nan_ground_truth(scored: dict[str, Path]) -> None:
    with h5py.File(scored["dataset"], "r+") as file:
        _set("/sessions/s02/clouds/kinect0/points", (0, 1), np.nan)(file)
    args = ["score", scored["dataset"], "--split", scored["split"], "--submission", scored["submission"]]
    refused(
        [*args, "-o", scored["root"] / "scores"],
        exit_code=1,
        names=[scored["dataset"], "s02/000000", "/sessions/s02/clouds/kinect0/points"],
        inputs=[scored["dataset"], scored["split"], scored["submission"]],
    )


# -- submissions ---------------------------------------------------------------------------------


@pytest.mark.parametrize("attribute", ["method", "split_sha256", "training_split_sha256", "training_identity"])
def test_score_refuses_a_submission_attribute_that_is_not_a_string(scored: dict[str, Path], attribute: str) -> None:
    with h5py.File(scored["submission"], "r+") as file:
        file.attrs[attribute] = np.arange(5)
    args = ["score", scored["dataset"], "--split", scored["split"], "--submission", scored["submission"]]
    line = refused(
        [*args, "-o", scored["root"] / "scores"],
        exit_code=1,
        names=[scored["submission"], f"/@{attribute}", "not a string"],
        inputs=[scored["dataset"], scored["split"], scored["submission"]],
    )
    assert "[0 1 2 3 4]" not in line


def test_a_valid_dataset_passes_the_header_checks(tmp_path: Path) -> None:
    """The builders' dataset reads back under the header checks (no false refusal of a valid file)."""
    given = write_dataset(tmp_path / "again.h5")
    with open_dataset(tmp_path / "again.h5") as data:
        assert list(data.views) == [view.name for view in given["views"]]
        data.check_header()
