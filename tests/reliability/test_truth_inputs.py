"""Bad truth, one line each: truth that disagrees with the mesh, and truth for hidden frames in a public file."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from reliability.refusal import fingerprint_inputs, refused, run_cli

from softprop_data.baselines import run_baseline
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, read_manifest, write_manifest


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("truth-inputs")
    config = SimulationConfig("balloon", frames=4, sessions=2, seed=1, depth_size=(32, 24))
    dataset = simulate(config, root / "balloon.h5", truth=True)
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s02"], leakage=False), split)
    submission = root / "rest.h5"
    run_baseline("rest", dataset, split, submission)
    public, labels = root / "public.h5", root / "labels.h5"
    made = run_cli(["export-public", dataset, "--split", split, "-o", public, "--labels-out", labels])
    assert made.exit_code == 0, made.output
    return {"root": root, "dataset": dataset, "split": split, "rest": submission, "public": public, "labels": labels}


def invalid(path: Path, *names: str) -> None:
    """``validate`` exits 1 with exactly one problem line, naming the file and ``names``; the file is untouched."""
    before = fingerprint_inputs([path])
    result = run_cli(["validate", path])
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 1 and len(lines) == 1, (result.exit_code, lines)
    for name in (str(path), *names):
        assert name in lines[0], f"{name} is not named in {lines[0]!r}"
    assert fingerprint_inputs([path]) == before


def _copy(scene: dict[str, Path], name: str, source: str = "dataset") -> Path:
    copy = scene["root"] / name
    shutil.copyfile(scene[source], copy)
    return copy


def test_validate_refuses_truth_with_fewer_vertices_than_the_mesh(scene: dict[str, Path]) -> None:
    broken = _copy(scene, "fewer.h5")
    with h5py.File(broken, "r+") as file:
        vertices = file["sessions/s01/truth/vertices"][()]
        del file["sessions/s01/truth/vertices"]
        file["sessions/s01/truth/vertices"] = vertices[:, :-5]
    invalid(broken, "/sessions/s01/truth/vertices", "along R")


def test_scoring_refuses_faces_that_index_past_the_truth_vertices(scene: dict[str, Path]) -> None:
    broken = _copy(scene, "faces.h5")
    with h5py.File(broken, "r+") as file:
        faces = file["body/rest_faces"][()]
        faces[0, 0] = len(file["body/rest_shape"]) + 3
        file["body/rest_faces"][...] = faces
    invalid(broken, "/body/rest_faces")
    arguments = ["score", broken, "--split", scene["split"], "--submission", scene["rest"]]
    line = refused(
        [*arguments, "-o", scene["root"] / "faces-scores"],
        exit_code=1,
        names=[broken, "/sessions/s02/truth/vertices", "/body/rest_faces"],
        inputs=[broken, scene["split"], scene["rest"]],
    )
    assert "validate" in line


def _leak_hidden_truth(public: Path, hidden_uid: str) -> None:
    session, index = hidden_uid.split("/")
    with h5py.File(public, "r+") as file:
        file[f"sessions/{session}/truth/present"][int(index)] = True
        file[f"sessions/{session}/truth/vertices"][int(index)] = np.ones_like(
            file[f"sessions/{session}/truth/vertices"][int(index)]
        )


def test_a_public_file_with_the_truth_of_a_hidden_frame_is_refused(scene: dict[str, Path]) -> None:
    hidden = read_manifest(scene["split"]).part("test").frame_uids[0]
    leaky = _copy(scene, "leaky.h5", "public")
    _leak_hidden_truth(leaky, hidden)
    invalid(leaky, "truth/present", "hidden frame")
    arguments = ["score", leaky, "--split", scene["split"], "--submission", scene["rest"], "--labels", scene["labels"]]
    refused(
        [*arguments, "-o", scene["root"] / "leaky-scores"],
        exit_code=1,
        names=[leaky, hidden, "export-public"],
        inputs=[leaky, scene["labels"]],
    )
