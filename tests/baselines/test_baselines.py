"""The KNN and rest-shape baselines: fitted on train only, scored like any submission."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.baselines import run_baseline
from softprop_data.cli import main
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("baselines")
    dataset = simulate(SimulationConfig("toy", frames=120, sessions=4, seed=3, depth_size=(160, 120)), root / "toy.h5")
    paths = {"root": root, "dataset": dataset}
    for method in ("random", "session"):
        paths[method] = root / f"{method}.json"
        write_manifest(make_split(dataset, method, leakage=False), paths[method])  # type: ignore[arg-type]
    return paths


def mean_hausdorff(toy: dict[str, Path], baseline: str, split: str) -> float:
    submission = toy["root"] / f"{baseline}-{split}.h5"
    run_baseline(baseline, toy["dataset"], toy[split], submission)
    output = toy["root"] / f"{baseline}-{split}-scores"
    return float(score_submission(toy["dataset"], toy[split], submission, output).results["hausdorff_mm"]["mean"])


def test_knn_beats_the_rest_shape_and_flatters_itself_on_a_random_split(toy: dict[str, Path]) -> None:
    knn_random, rest_random = mean_hausdorff(toy, "knn", "random"), mean_hausdorff(toy, "rest", "random")
    knn_session = mean_hausdorff(toy, "knn", "session")
    assert knn_random < rest_random
    assert knn_random < knn_session  # leakage: neighbouring frames of the same session


def test_the_command_reports_runtime_and_stored_floats(toy: dict[str, Path]) -> None:
    output = toy["root"] / "cli-knn.h5"
    result = CliRunner().invoke(
        main, ["baseline", "knn", str(toy["dataset"]), "--split", str(toy["session"]), "-o", str(output), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["frames"] > 0 and summary["stored_floats"] > summary["pca_dims"]
    again = CliRunner().invoke(
        main, ["baseline", "knn", str(toy["dataset"]), "--split", str(toy["session"]), "-o", str(output)]
    )
    assert again.exit_code == 2


def test_knn_returns_the_training_cloud_for_a_training_image(toy: dict[str, Path]) -> None:
    from softprop_data.baselines.knn import fit_knn, knn_stored_floats
    from softprop_data.features import thumbnail_features
    from softprop_data.format import open_dataset

    with open_dataset(toy["dataset"]) as dataset:
        train = list(range(0, len(dataset), 2))
        model = fit_knn(dataset, train)
        view = next(iter(dataset.views))
        for index in train[:5]:
            nearest = model.nearest(model.project(thumbnail_features(dataset, index)), view)
            assert nearest == index
            np.testing.assert_array_equal(dataset.cloud(view, nearest), dataset.cloud(view, index))
        assert knn_stored_floats(dataset, train) == model.stored_floats(dataset)
