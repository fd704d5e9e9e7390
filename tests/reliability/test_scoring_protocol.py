"""Protocol 1.1 end to end: floor and scoring fingerprint on simulated truth, and its refusals (one line, exit 1)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from softprop_data.format import open_dataset
from softprop_data.metrics import sample_surface
from softprop_data.scoring import FloorError, ResultsError, SubmissionInfo, SubmissionWriter, score_floor
from softprop_data.scoring.results import ScoreResults
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest
from tests.reliability.refusal import refused


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("protocol")
    config = SimulationConfig("balloon", frames=6, sessions=2, seed=3, image_size=(16, 16), depth_size=(64, 48))
    dataset = simulate(config, root / "truth.h5", truth=True)
    plain = simulate(config, root / "plain.h5")
    paths = {"root": root, "dataset": Path(dataset), "plain": Path(plain)}
    for name in ("dataset", "plain"):
        split = root / f"{name}-split.json"
        write_manifest(make_split(paths[name], "session", leakage=False), split)
        paths[f"{name}-split"] = split
    return paths


def submission(scene: dict[str, Path], name: str, path: Path, views: str = "per-view") -> Path:
    with open_dataset(scene[name]) as dataset:
        manifest = json.loads(scene[f"{name}-split"].read_text())
        sha = __import__("hashlib").sha256(scene[f"{name}-split"].read_bytes()).hexdigest()
        info = SubmissionInfo("truth-cloud", dataset.fingerprint, sha)
        names = ["all"] if views == "all" else list(dataset.views)
        with SubmissionWriter(path, info, names) as writer:
            for uid in manifest["parts"]["test"]["frame_uids"]:
                index = dataset.index_of(uid)
                clouds = [dataset.cloud(view, index) for view in dataset.views]
                present = [cloud for cloud in clouds if cloud is not None]
                if views == "all":
                    writer.add(uid, {"all": np.concatenate(present)})
                else:
                    writer.add(
                        uid, {v: c if c is not None else present[0] for v, c in zip(dataset.views, clouds, strict=True)}
                    )
    return path


def test_a_dataset_with_truth_reports_a_floor_and_a_stable_scoring_fingerprint(scene, tmp_path: Path) -> None:
    sub = submission(scene, "dataset", tmp_path / "s.h5")
    first = score_submission(scene["dataset"], scene["dataset-split"], sub, tmp_path / "a").results
    second = score_submission(scene["dataset"], scene["dataset-split"], sub, tmp_path / "b").results
    assert first["floor"] is not None and first["floor"]["points"] == "as submitted"
    assert set(first["floor"]["metrics"]) >= {"hausdorff_mm", "hd95_mm", "legacy_deepsoro_m2"}
    assert first["floor"]["metrics"]["hausdorff_mm"]["count"] == first["hausdorff_mm"]["count"]
    assert first["scoring_fingerprint"] == second["scoring_fingerprint"] and "floor" in first["floor_note"]
    board = score_floor(scene["dataset"], scene["dataset-split"], points=2000)
    assert board.to_dict()["points"] == 2000 and set(board.to_dict()) == set(first["floor"])
    floors = [floor["metrics"]["hausdorff_mm"]["mean"] for floor in (first["floor"], board.to_dict())]
    # the seen side only (the hidden side would be ~200 mm on this 250 mm balloon); what remains is the noise and
    # the rim that 10 mm pixels and the Kinect's grazing cut-off never return: measured 29 mm, hd95 10 mm at 2,000
    # points (the submission's ~430 points per frame leave gaps: hd95 22 mm)
    assert max(floors) < 45.0 and board.to_dict()["metrics"]["hd95_mm"]["mean"] < 15.0


def test_a_dataset_without_truth_has_no_floor_and_says_so(scene, tmp_path: Path) -> None:
    sub = submission(scene, "plain", tmp_path / "s.h5")
    results = score_submission(scene["plain"], scene["plain-split"], sub, tmp_path / "out").results
    assert results["floor"] is None and "no noiseless truth" in results["floor_note"]
    with pytest.raises(FloorError, match="no noiseless truth"):
        score_floor(scene["plain"], scene["plain-split"])


def test_1_0_results_stay_readable_labelled_and_are_refused_where_1_1_is_needed(scene, tmp_path: Path) -> None:
    sub = submission(scene, "plain", tmp_path / "s.h5")
    current = score_submission(scene["plain"], scene["plain-split"], sub, tmp_path / "out").results
    old = {k: v for k, v in current.items() if k not in ("floor", "floor_note", "scoring_fingerprint", "visibility")}
    old["metric_version"] = "softprop-metrics/1.0"
    read = ScoreResults.from_dict(old)
    assert read.is_legacy_version and read.version_label.startswith("1.0") and read.floor is None
    with pytest.raises(ResultsError, match=r"softprop-metrics/1\.1 is needed"):
        ScoreResults.from_dict(old, require="1.1", where="entry.json")


def test_a_whole_body_submission_on_frames_without_a_valid_pose_is_refused(scene, tmp_path: Path) -> None:
    dataset = tmp_path / "nopose.h5"
    dataset.write_bytes(scene["dataset"].read_bytes())
    with h5py.File(dataset, "r+") as file:
        for session in file["sessions"]:
            base = file[f"sessions/{session}"]
            frames = base["time_ns"].shape[0]
            if "pose" not in base:
                group = base.create_group("pose")
                group.attrs["source"] = "tags"
                group.create_dataset("matrix", data=np.tile(np.eye(4), (frames, 1, 1)))
                group.create_dataset("valid", data=np.zeros(frames, bool))
            base["pose/valid"][...] = False
    sub = submission(scene, "dataset", tmp_path / "all.h5", views="all")
    out = tmp_path / "out"
    args = ["score", dataset, "--split", scene["dataset-split"], "--submission", sub, "-o", out]
    line = refused(args, exit_code=1, names=["/views/all", "pose/valid"], inputs=[dataset, sub])
    assert "per view" in line and not out.exists()


def test_a_mask_of_the_wrong_shape_is_one_line(scene, tmp_path: Path) -> None:
    dataset = tmp_path / "badmask.h5"
    dataset.write_bytes(scene["dataset"].read_bytes())
    with h5py.File(dataset, "r+") as file:
        for session in file["sessions"]:
            group = file[f"sessions/{session}/clouds"]
            view = next(iter(group))
            for name in ("pixel_class", "visibility"):
                if name in group[view]:
                    data = group[view][name]
                    shape, dtype = data.shape, data.dtype
                    del group[view][name]
                    group[view].create_dataset(name, data=np.zeros((shape[0], shape[1] + 1, shape[2]), dtype))
    sub = submission(scene, "dataset", tmp_path / "s.h5")
    out = tmp_path / "out"
    args = ["score", dataset, "--split", scene["dataset-split"], "--submission", sub, "-o", out]
    refused(args, exit_code=1, names=[str(dataset)], inputs=[dataset, sub])
    assert not out.exists()


def test_the_true_whole_body_scores_near_the_floor_on_a_turning_toy_and_pays_for_its_hidden_side_plainly(
    tmp_path: Path,
) -> None:
    config = SimulationConfig("toy", frames=6, sessions=2, seed=5, image_size=(16, 16), depth_size=(160, 120))
    dataset = Path(simulate(config, tmp_path / "toy.h5", truth=True))
    split = tmp_path / "split.json"
    write_manifest(make_split(dataset, "session", leakage=False), split)
    manifest = json.loads(split.read_text())
    sha = __import__("hashlib").sha256(split.read_bytes()).hexdigest()
    with open_dataset(dataset) as data:
        info = SubmissionInfo("truth-surface", data.fingerprint, sha)
        faces = np.asarray(data.body.rest_faces)
        turns = {round(float(np.degrees(np.arccos(data.pose(i).matrix[0, 0]))), 0) for i in range(len(data))}
        with SubmissionWriter(tmp_path / "all.h5", info, ["all"]) as writer:
            for uid in manifest["parts"]["test"]["frame_uids"]:
                truth = data.truth(data.index_of(uid))
                writer.add(uid, {"all": sample_surface(truth, faces, 20_000, 1).astype(np.float32)})
    assert len(turns) > 2  # the toy is held in several world poses
    results = score_submission(dataset, split, tmp_path / "all.h5", tmp_path / "out").results
    visible, plain = results["visible_hausdorff_mm"]["mean"], results["hausdorff_mm"]["mean"]
    floor = results["floor"]["metrics"]["visible_hausdorff_mm"]["mean"]
    assert visible < 1.25 * floor + 2.0 and plain > 2.0 * visible
