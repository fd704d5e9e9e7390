"""The linear baseline: ridge from image features to the truth's shape PCA, chosen on val, as ``/views/all``."""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.baselines import BaselineUsageError, LinearGrid, fit_linear, run_baseline
from softprop_data.baselines.linear_features import FEATURES, frame_features
from softprop_data.cli import main
from softprop_data.features import thumbnail_features
from softprop_data.format import open_dataset
from softprop_data.scoring.submission import ALL_VIEWS, open_submission
from softprop_data.splits import SplitPart, manifest_sha256, read_manifest, training_identity, write_manifest
from softprop_data.splits.manifest import with_training_identity

PARTS = ("train", "val", "test")
REST_ONLY = LinearGrid(features=("thumb14",), components=(0,), ridges=(1.0,))


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """toy-v3 at scale 0.005 (30 training frames, 1 val, 2 test), its interp board, and rest and linear on it."""
    root = tmp_path_factory.mktemp("linear")
    paths: dict[str, Any] = {"root": root, **{name: root / name for name in ("toy.h5", "split.json")}}
    data, split = str(paths["toy.h5"]), str(paths["split.json"])
    commands = [
        ["simulate", "--preset", "toy-v3", "--scale", "0.005", "-o", data],
        ["split", data, "--preset", "toy-v3", "--board", "interp", "-o", split],
        ["baseline", "rest", data, "--split", split, "-o", str(root / "rest.h5")],
        ["baseline", "linear", data, "--split", split, "-o", str(root / "linear.h5"), "--json"],
    ]
    for command in commands:
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 0, result.output
    paths["summary"] = json.loads(result.output)
    return paths


def _copy(toy: dict[str, Any], name: str, edit: Callable[[h5py.File], None]) -> Path:
    """A copy of the toy with ``edit`` applied to its HDF5 file (its recorded fingerprint, which the split cites,
    stays)."""
    path = toy["root"] / name
    if not path.exists():
        shutil.copyfile(toy["toy.h5"], path)
        with h5py.File(path, "r+") as file:
            edit(file)
    return path


def _points(path: Path) -> list[bytes]:
    with open_submission(path) as submission:
        return [submission.cloud(ALL_VIEWS, row).tobytes() for row in range(len(submission.frame_uids))]


def test_linear_submits_the_whole_body_records_its_choice_and_what_it_learnt_from(toy: dict[str, Any]) -> None:
    summary = toy["summary"]
    manifest = read_manifest(toy["split.json"])
    assert summary["method"] == "linear" and summary["frames"] == len(manifest.part("test").frame_uids)
    assert summary["features"] in FEATURES and summary["components"] in (0, 1, 2, 4, 8, 16)
    assert summary["val_frames"] == len(manifest.part("val").frame_uids) and summary["candidates"] > 1
    assert summary["val_vertex_rmse_mm"] <= summary["val_rest_rmse_mm"]  # the rest shape is a candidate
    with open_submission(toy["root"] / "linear.h5") as submission:
        assert list(submission.views) == [ALL_VIEWS]
        assert submission.cloud(ALL_VIEWS, 0).shape == (10_000, 3)
        assert submission.info.training_split_sha256 == manifest_sha256(toy["split.json"])
        assert submission.info.training_identity == training_identity(manifest)
        assert f"val chose {summary['features']}, k = {summary['components']}, " in submission.info.description


def test_at_zero_components_linear_is_the_rest_baseline_bit_for_bit(toy: dict[str, Any]) -> None:
    output = toy["root"] / "linear-rest.h5"
    run = run_baseline("linear", toy["toy.h5"], toy["split.json"], output, grid=REST_ONLY)
    assert run.choice is not None and run.choice.components == 0 and run.choice.features is None
    assert run.choice.val_vertex_rmse_mm == run.choice.val_rest_rmse_mm
    assert _points(output) == _points(toy["root"] / "rest.h5")
    assert run.stored_floats == 3 * 10_000


def _linear_truth(file: h5py.File, toy: dict[str, Any]) -> None:
    """Rewrite every frame's truth as V₀ + Σ_j a_j(φ) E_j: two fixed displacement fields E_j whose amplitudes are
    linear in KNN's thumbnails φ (in the span of the centred training thumbnails, so ridge can recover them)."""
    manifest = read_manifest(toy["split.json"])
    with open_dataset(toy["toy.h5"]) as dataset:
        rest = np.asarray(dataset.body.rest_shape, np.float64)
        features = np.stack([thumbnail_features(dataset, index) for index in range(len(dataset))]).astype(np.float64)
        train = [dataset.index_of(uid) for uid in manifest.part("train").frame_uids]
        refs = [dataset.frame_ref(index) for index in range(len(dataset))]
    rng = np.random.default_rng(7)
    centred = features - features[train].mean(axis=0)
    amplitudes = centred @ (centred[train].T @ rng.normal(size=(len(train), 2)))
    amplitudes *= 10.0 / amplitudes[train].std(axis=0)  # 10 mm each, over the training frames
    fields = rng.normal(size=(2, rest.size))
    shapes = rest.reshape(-1) + amplitudes @ fields
    for ref, shape in zip(refs, shapes, strict=True):
        file[f"sessions/{ref.session}/truth/vertices"][ref.local_index] = shape.reshape(rest.shape).astype(np.float32)
        file[f"sessions/{ref.session}/truth/present"][ref.local_index] = True


def _rmse(dataset: Any, model: Any, indices: list[int]) -> float:
    """The vertex RMSE (mm) of the model's predictions over ``indices``, computed from the vertices themselves."""
    squared = [((model.vertices(dataset, index) - dataset.truth(index)) ** 2).sum(axis=1) for index in indices]
    return float(np.sqrt(np.concatenate(squared).mean()))


def test_the_val_error_it_chooses_by_is_the_vertex_rmse_of_its_predictions(toy: dict[str, Any]) -> None:
    manifest = read_manifest(toy["split.json"])
    with open_dataset(toy["toy.h5"]) as dataset:
        train, val = ([dataset.index_of(uid) for uid in manifest.part(part).frame_uids] for part in PARTS[:2])
        model, choice = fit_linear(dataset, train, val)
        assert choice.components > 0 and choice.val_vertex_rmse_mm < choice.val_rest_rmse_mm
        assert choice.val_vertex_rmse_mm == pytest.approx(_rmse(dataset, model, val), rel=1e-6)
        rest = np.sqrt(np.concatenate([((dataset.truth(i) - model.rest) ** 2).sum(axis=1) for i in val]).mean())
        assert choice.val_rest_rmse_mm == pytest.approx(rest, rel=1e-9)
    with pytest.raises(BaselineUsageError, match=r"linear features \['thumb15'\]: use some of thumb14"):
        LinearGrid(features=("thumb15",), components=(0,), ridges=(1.0,))


def test_linear_recovers_a_displacement_that_is_a_linear_function_of_the_images(toy: dict[str, Any]) -> None:
    path = _copy(toy, "linear-truth.h5", lambda file: _linear_truth(file, toy))
    manifest = read_manifest(toy["split.json"])
    with open_dataset(path) as dataset:
        train, val, test = ([dataset.index_of(uid) for uid in manifest.part(part).frame_uids] for part in PARTS)
        model, choice = fit_linear(dataset, train, val)
        assert (choice.features, choice.components) == ("thumb14", 2)  # the rank of the displacements
        assert choice.val_vertex_rmse_mm < 0.01 * choice.val_rest_rmse_mm
        assert choice.val_vertex_rmse_mm == pytest.approx(_rmse(dataset, model, val), rel=1e-6)
        for index in test:  # never seen, neither to fit nor to choose
            truth = np.asarray(dataset.truth(index), np.float64)
            moved = np.sqrt(((truth - model.rest) ** 2).sum(axis=1).mean())
            error = np.sqrt(((model.vertices(dataset, index) - truth) ** 2).sum(axis=1).mean())
            assert moved > 1.0 and error < 0.01 * moved


def _scramble_test_images(file: h5py.File, sessions: tuple[str, ...]) -> None:
    rng = np.random.default_rng(3)
    for session in sessions:
        for images in file[f"sessions/{session}/images"].values():
            images[...] = rng.integers(0, 256, images.shape, dtype=np.uint8)


def test_the_choice_is_made_on_val_alone_and_runs_are_identical(toy: dict[str, Any]) -> None:
    sessions = read_manifest(toy["split.json"]).part("test").sessions
    scrambled = _copy(toy, "scrambled-test.h5", lambda file: _scramble_test_images(file, sessions))
    runs = []
    for path, output in ((toy["toy.h5"], "again.h5"), (scrambled, "scrambled.h5")):
        runs.append(run_baseline("linear", path, toy["split.json"], toy["root"] / output))
    first, scrambled_run = runs
    assert first.choice == scrambled_run.choice and first.choice is not None and first.choice.components > 0
    assert _points(toy["root"] / "scrambled.h5") != _points(toy["root"] / "linear.h5")  # the test images are read
    # deterministic: the CLI's run and this one are the same submission but for the measured runtime
    assert _points(toy["root"] / "again.h5") == _points(toy["root"] / "linear.h5")
    assert _attributes(toy["root"] / "again.h5") == _attributes(toy["root"] / "linear.h5")


def _attributes(path: Path) -> dict[str, Any]:
    with h5py.File(path, "r") as file:
        found = {key: file.attrs[key] for key in file.attrs if key != "runtime_ms_per_frame"}
        found["frame_uid"] = list(file["frame_uid"].asstr()[...])
        found["offsets"] = file[f"views/{ALL_VIEWS}/offsets"][...].tolist()
        return found


def test_the_features_start_from_knns_thumbnails(toy: dict[str, Any]) -> None:
    with open_dataset(toy["toy.h5"]) as dataset:
        found = frame_features(dataset, 0, list(FEATURES.values()))
        np.testing.assert_array_equal(found["thumb14"], thumbnail_features(dataset, 0))
        assert found["thumb24"].size == len(dataset.cameras) * 24 * 24 * 3
        per_camera = found["thumb14-std"].reshape(len(dataset.cameras), -1, 3)
        np.testing.assert_allclose(per_camera.mean(axis=1), 0.0, atol=1e-6)  # each camera's own mean removed


def _no_truth(file: h5py.File) -> None:
    for session in file["sessions"].values():
        del session["truth"]


def _without(session: str) -> Callable[[h5py.File], None]:
    def edit(file: h5py.File) -> None:
        file[f"sessions/{session}/truth/present"][0] = False

    return edit


def _no_val_split(toy: dict[str, Any]) -> Path:
    manifest = read_manifest(toy["split.json"])
    val, dropped = manifest.part("val"), manifest.part("dropped")
    merged = SplitPart("dropped", dropped.frame_uids + val.frame_uids, dropped.sessions + val.sessions)
    parts = (*(part for part in manifest.parts if part.name not in ("val", "dropped")), merged)
    path = toy["root"] / "no-val.json"
    write_manifest(with_training_identity(dataclasses.replace(manifest, parts=parts)), path)
    return path


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("no-truth", r"30 of the 30 train frame\(s\) store no truth \(first: s01/000000\)"),
        ("train-frame", r"1 of the 30 train frame\(s\) store no truth \(first: s01/000000\)"),
        ("val-frame", r"1 of the 1 val frame\(s\) store no truth \(first: s07/000000\)"),
        ("no-val", r"the split has no val frames, .* chooses its features, components and ridge on val"),
    ],
)
def test_inputs_it_cannot_learn_or_choose_from_are_bad_usage(toy: dict[str, Any], case: str, message: str) -> None:
    data, split = toy["toy.h5"], toy["split.json"]
    if case == "no-truth":
        data = _copy(toy, "no-truth.h5", _no_truth)
    elif case in ("train-frame", "val-frame"):
        data = _copy(toy, f"{case}.h5", _without("s01" if case == "train-frame" else "s07"))
    else:
        split = _no_val_split(toy)
    output = toy["root"] / f"refused-{case}.h5"
    with pytest.raises(BaselineUsageError, match=message):
        run_baseline("linear", data, split, output)
    result = CliRunner().invoke(main, ["baseline", "linear", str(data), "--split", str(split), "-o", str(output)])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output
    assert result.output.startswith("error: ") and not output.exists()
