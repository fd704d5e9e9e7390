"""Leakage in shape space (manifest 1.1), v2 official splits with a val part, and v1 splits kept byte for byte."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.format import open_dataset
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.simulate.presets import get_preset
from softprop_data.splits import SplitError, make_split, official_split, read_manifest, write_manifest
from softprop_data.splits.shape import CLOUD_POINTS, TRUTH_VERTICES, chamfer_to_each

SCHEMA = Path(__file__).resolve().parents[1] / "schemas" / "split-1.1.json"
HEAD_TOY_V1_SPLIT_SHA256 = {
    "87793dd91f5dc9212e2e057aaf7866044578e2ab19b1d7eb145bd9c0ef502b9a",
    "7c7fc73cf745c241a55e729a4af01fa7445ad4611ad975fe7ce00c3435d90e2d",
}
"""``split --preset toy-v1`` of toy-v1 at scale 0.004, depth 32x24, written by the code before manifest 1.1 (git
archive 57f1ff6): one per CPU it ran on (an Intel Xeon @ 2.00GHz, an AMD EPYC with AVX-512), since the manifest cites
the dataset's fingerprint and v1 renders differ by a few ulp between CPUs (docs/simulator.md)."""


@pytest.fixture(scope="module")
def with_truth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = SimulationConfig("toy", frames=32, sessions=4, seed=2, depth_size=(32, 24))
    return simulate(config, tmp_path_factory.mktemp("truth") / "toy.h5", truth=True)


@pytest.fixture(scope="module")
def without_truth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = SimulationConfig("toy", frames=24, sessions=3, seed=2, depth_size=(32, 24))
    return simulate(config, tmp_path_factory.mktemp("plain") / "toy.h5")


def _labels(manifest) -> dict[str, str]:  # type: ignore[no-untyped-def]
    return {uid: part.name for part in manifest.parts for uid in part.frame_uids}


def _brute_force(distances: np.ndarray, sessions: list[str], parts: list[str]) -> tuple[float, float]:
    """(fraction, threshold) from a full matrix of pairwise distances, frame by frame."""
    steps = [distances[i, i + 1] for i in range(len(sessions) - 1) if sessions[i] == sessions[i + 1]]
    threshold = float(np.median(steps))
    train = [i for i, part in enumerate(parts) if part == "train"]
    test = [i for i, part in enumerate(parts) if part == "test"]
    close = [min(distances[i, j] for j in train) < threshold for i in test]
    return float(np.mean(close)), threshold


def test_the_shape_figure_is_the_truth_rms_rule_of_image_space(with_truth: Path) -> None:
    manifest = make_split(with_truth, "random")
    leakage = manifest.leakage
    assert leakage is not None and leakage.shape_distance == "truth_rms" and manifest.version == "1.1.0"
    with open_dataset(with_truth) as dataset:
        uids = dataset.frame_uids()
        truths = np.stack([dataset.truth(index) for index in range(len(dataset))]).astype(np.float64)  # type: ignore[arg-type]
        sessions = [dataset.frame_ref(index).session for index in range(len(dataset))]
    picks = np.unique(np.linspace(0, truths.shape[1] - 1, min(TRUTH_VERTICES, truths.shape[1])).round().astype(int))
    sub = truths[:, picks]
    rms = np.sqrt(((sub[:, None] - sub[None, :]) ** 2).sum(axis=3).mean(axis=2))
    labels = _labels(manifest)
    fraction, threshold = _brute_force(rms, sessions, [labels[uid] for uid in uids])
    assert leakage.shape_threshold_mm == pytest.approx(threshold, rel=1e-5)
    assert leakage.shape_near_duplicate_fraction == pytest.approx(fraction)
    assert fraction > 0.25 and "shape space" in leakage.verdict


def test_without_truth_the_shape_figure_is_the_chamfer_of_ground_truth_clouds(without_truth: Path) -> None:
    manifest = make_split(without_truth, "random", ratio=(2, 1))
    leakage = manifest.leakage
    assert leakage is not None and leakage.shape_distance == "cloud_chamfer"
    with open_dataset(without_truth) as dataset:
        clouds = []
        for index in range(len(dataset)):
            merged = np.concatenate([dataset.cloud(view, index) for view in dataset.views])  # type: ignore[misc]
            clouds.append(merged[np.linspace(0, len(merged) - 1, CLOUD_POINTS).round().astype(int)])
        uids, sessions = dataset.frame_uids(), [dataset.frame_ref(i).session for i in range(len(dataset))]
    count = len(clouds)
    chamfer = np.zeros((count, count))
    for i in range(count):
        for j in range(count):
            d = np.linalg.norm(clouds[i][:, None].astype(np.float64) - clouds[j][None, :], axis=2)
            chamfer[i, j] = d.min(axis=1).mean() / 2 + d.min(axis=0).mean() / 2
    labels = _labels(manifest)
    fraction, threshold = _brute_force(chamfer, sessions, [labels[uid] for uid in uids])
    assert leakage.shape_threshold_mm == pytest.approx(threshold, rel=1e-5)
    assert leakage.shape_near_duplicate_fraction == pytest.approx(fraction)


def test_the_blocked_chamfer_equals_a_pairwise_loop() -> None:
    rng = np.random.default_rng(0)
    query, clouds = rng.normal(size=(7, 3)) * 10, rng.normal(size=(5, 9, 3)) * 10
    got = chamfer_to_each(query, clouds)
    for cloud, value in zip(clouds, got, strict=True):
        d = np.linalg.norm(query[:, None] - cloud[None, :], axis=2)
        assert value == pytest.approx(d.min(axis=1).mean() / 2 + d.min(axis=0).mean() / 2, rel=1e-5)


def test_a_shape_manifest_is_version_1_1_follows_its_schema_and_reads_back(with_truth: Path, tmp_path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path = tmp_path / "split.json"
    manifest = make_split(with_truth, "session")
    write_manifest(manifest, path)
    document = json.loads(path.read_text())
    jsonschema.validate(document, json.loads(SCHEMA.read_text()))
    assert document["version"] == "1.1.0" and document["leakage"]["shape_distance"] == "truth_rms"
    assert read_manifest(path) == manifest
    plain = make_split(with_truth, "session", shape=False)
    assert plain.version == "1.0.0" and "shape_distance" not in plain.to_dict()["leakage"]
    document["leakage"]["shape_distance"] = "vibes"
    path.write_text(json.dumps(document))
    with pytest.raises(SplitError, match=r"leakage\.shape_distance is 'vibes', not one of truth_rms, cloud_chamfer"):
        read_manifest(path)


def test_split_show_prints_both_fractions(with_truth: Path, tmp_path: Path) -> None:
    output = tmp_path / "split.json"
    assert CliRunner().invoke(main, ["split", str(with_truth), "-o", str(output)]).exit_code == 0
    shown = CliRunner().invoke(main, ["split", "show", str(output)])
    assert shown.exit_code == 0, shown.output
    assert "image space 0.0%, shape space 0.0% (truth_rms, threshold" in shown.output


def test_split_preset_v1_writes_the_bytes_of_before(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    dataset = simulate(get_preset("toy-v1").config(0.004, depth_size=(32, 24)), tmp_path / "toy.h5")
    written = official_split(dataset, "toy-v1", tmp_path / "split.json")
    assert written.manifest.version == "1.0.0" and not written.manifest.leakage.has_shape  # type: ignore[union-attr]
    assert written.sha256 in HEAD_TOY_V1_SPLIT_SHA256


def test_a_v2_official_split_has_train_val_and_test_sessions_and_the_shape_figure(
    with_truth: Path, tmp_path: Path
) -> None:
    preset = dataclasses.replace(
        get_preset("toy-v1"), name="toy-v2", generation=2, val_sessions=("s03",), test_sessions=("s04",)
    )
    written = official_split(with_truth, preset, tmp_path / "split.json")
    manifest = written.manifest
    assert [part.name for part in manifest.parts] == ["train", "val", "test"]
    assert manifest.part("val").sessions == ("s03",) and manifest.part("test").sessions == ("s04",)
    assert manifest.part("train").sessions == ("s01", "s02")
    assert manifest.parameters == {"fold": 0, "test_sessions": ["s04"], "val_sessions": ["s03"]}
    assert manifest.version == "1.1.0" and manifest.leakage is not None and manifest.leakage.has_shape
    assert read_manifest(written.path) == manifest
    with pytest.raises(SplitError, match="has no session s09, the val part of preset toy-v2"):
        official_split(with_truth, dataclasses.replace(preset, val_sessions=("s09",)), tmp_path / "other.json")
