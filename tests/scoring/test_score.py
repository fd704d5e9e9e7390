"""score: every number recomputed from the submitted clouds; bad submissions refused, nothing written."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.format import open_dataset
from softprop_data.scoring import SubmissionError, SubmissionInfo, SubmissionWriter
from softprop_data.scoring import submission as submission_module
from softprop_data.scoring.results import ScoreResults
from softprop_data.scoring.rows import limit_openmp
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path | str]:
    root = tmp_path_factory.mktemp("score")
    dataset = simulate(
        SimulationConfig("balloon", frames=12, sessions=3, seed=1, image_size=(16, 16), depth_size=(64, 48)),
        root / "b.h5",
    )
    split = root / "split.json"
    sha = write_manifest(make_split(dataset, "session", leakage=False), split)
    return {"root": root, "dataset": dataset, "split": split, "sha": sha}


def write_submission(
    setup: dict[str, Path | str],
    path: Path,
    change: Callable[[str, np.ndarray], np.ndarray] | None = None,
    uids: list[str] | None = None,
) -> Path:
    """The ground truth itself, as a submission (optionally changed per frame)."""
    with open_dataset(setup["dataset"]) as dataset:
        manifest = json.loads(Path(setup["split"]).read_text())
        chosen = uids if uids is not None else manifest["parts"]["test"]["frame_uids"]
        info = SubmissionInfo("ground-truth", dataset.fingerprint, str(setup["sha"]))
        with SubmissionWriter(path, info, ["kinect0"]) as writer:
            for uid in chosen:
                cloud = dataset.cloud("kinect0", dataset.index_of(uid))
                assert cloud is not None
                writer.add(uid, {"kinect0": cloud if change is None else change(uid, cloud)})
    return path


def run(setup: dict[str, Path | str], submission: Path, name: str) -> Path:
    output = Path(setup["root"]) / name
    score_submission(setup["dataset"], setup["split"], submission, output)
    return output


def test_scoring_the_ground_truth_gives_zero_hausdorff_and_full_f_score(
    setup: dict[str, Path | str], tmp_path: Path
) -> None:
    output = run(setup, write_submission(setup, tmp_path / "gt.h5"), "gt-out")
    results = json.loads((output / "results.json").read_text())
    assert results["hausdorff_mm"]["max"] == 0.0 and results["chamfer_mm"]["mean"] == 0.0
    assert results["fscore@5mm"]["mean"] == 1.0 and results["relative_error"] == 0.0
    assert results["metric_version"] == "softprop-metrics/1.1" and results["hd95_mm"]["max"] == 0.0
    assert results["legacy_deepsoro_m2"]["max"] == 0.0 and len(results["scoring_fingerprint"]) == 64
    assert results["visibility"]["radius_factor"] == 2.5 and isinstance(results["floor_note"], str)
    assert results["split_sha256"] == setup["sha"] and len(results["submission_sha256"]) == 64
    assert results["visible_hausdorff_mm"]["max"] == 0.0
    rows = list(csv.DictReader((output / "per_frame.csv").open()))
    assert len(rows) == results["frames"] and {"frame_uid", "session_id", "view", "hausdorff_mm", "chamfer_mm"} <= set(
        rows[0]
    )
    assert (output / "hausdorff_histogram.png").stat().st_size > 0


def test_the_returned_results_are_the_results_file_and_name_the_plots(
    setup: dict[str, Path | str], tmp_path: Path
) -> None:
    output = tmp_path / "out"
    scored = score_submission(setup["dataset"], setup["split"], write_submission(setup, tmp_path / "gt.h5"), output)
    assert scored.results == json.loads((output / "results.json").read_text())
    assert scored.scores.plots == ("hausdorff_histogram.png", "hausdorff_by_session.png")
    assert list(scored.results)[-7:] == [
        "frames",
        "scored_frame_views",
        "plots",
        "floor",
        "floor_note",
        "scoring_fingerprint",
        "visibility",
    ]
    assert ScoreResults.from_dict(scored.results, require="1.1") == scored.scores
    assert scored.scores.frames == scored.results["frames"] and "visible_hausdorff_mm" in scored.scores.metrics


def test_scoring_limits_openmp_while_it_runs_unless_a_thread_count_was_chosen(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with limit_openmp():
        assert os.environ["OMP_NUM_THREADS"] == "3"
    assert os.environ["OMP_NUM_THREADS"] == "3"
    monkeypatch.delenv("OMP_NUM_THREADS")
    with limit_openmp():
        assert os.environ["OMP_NUM_THREADS"] == "1"
    assert "OMP_NUM_THREADS" not in os.environ, "torch imported after scoring must still see every core"


def test_a_shifted_prediction_scores_the_shift(setup: dict[str, Path | str], tmp_path: Path) -> None:
    shifted = write_submission(
        setup, tmp_path / "shift.h5", lambda uid, cloud: cloud + np.array([3.0, 0.0, 0.0], np.float32)
    )
    results = json.loads((run(setup, shifted, "shift-out") / "results.json").read_text())
    assert results["hausdorff_mm"]["median"] <= 3.0 + 1e-4 and results["hausdorff_mm"]["median"] > 1.0


def test_the_command_prints_a_table_and_refuses_a_used_output(setup: dict[str, Path | str], tmp_path: Path) -> None:
    submission = write_submission(setup, tmp_path / "gt.h5")
    arguments = [
        "score",
        str(setup["dataset"]),
        "--split",
        str(setup["split"]),
        "--submission",
        str(submission),
        "-o",
        str(tmp_path / "out"),
    ]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert "hausdorff_mm" in result.output and "relative error" in result.output
    again = CliRunner().invoke(main, arguments)
    assert again.exit_code == 1 and "not empty" in again.output


def _edit(path: Path, change: Callable[[h5py.File], None]) -> Path:
    with h5py.File(path, "r+") as file:
        change(file)
    return path


def _as_float64(file: h5py.File) -> None:
    points = file["views/kinect0/points"][()]
    del file["views/kinect0/points"]
    file["views/kinect0/points"] = points.astype(np.float64)


def _nan(file: h5py.File) -> None:
    file["views/kinect0/points"][0] = [np.nan, 0.0, 0.0]


def _empty(file: h5py.File) -> None:
    offsets = file["views/kinect0/offsets"][()]
    offsets[1] = 0
    file["views/kinect0/offsets"][...] = offsets


def _external(file: h5py.File) -> None:
    file["views/kinect0/elsewhere"] = h5py.ExternalLink("/etc/passwd", "/x")


def _soft(file: h5py.File) -> None:
    file["alias"] = h5py.SoftLink("/views/kinect0/points")


def _virtual(file: h5py.File) -> None:
    layout = h5py.VirtualLayout(shape=(4,), dtype=np.float32)
    layout[:] = h5py.VirtualSource("/nonexistent.h5", "data", shape=(4,))
    file.create_virtual_dataset("virtual", layout)


BAD = {
    "wrong dtype": (_as_float64, "give \\(P, 3\\) float32 mm"),
    "nan": (_nan, "NaN or Inf"),
    "empty cloud": (_empty, "has an empty cloud"),
    "external link": (_external, "is an external link"),
    "soft link": (_soft, "is a soft link"),
    "virtual dataset": (_virtual, "is a virtual dataset"),
    "fingerprint": (lambda f: f.attrs.__setitem__("dataset_fingerprint", "0" * 64), "made for dataset 000000000000"),
    "split": (lambda f: f.attrs.__setitem__("split_sha256", "1" * 64), "made for split 111111111111"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_submissions_are_refused_with_one_message_and_nothing_written(
    setup: dict[str, Path | str], tmp_path: Path, case: str
) -> None:
    change, message = BAD[case]
    submission = _edit(write_submission(setup, tmp_path / "bad.h5"), change)
    with pytest.raises(SubmissionError, match=message):
        score_submission(setup["dataset"], setup["split"], submission, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert not any(tmp_path.glob(".out.*"))


def test_missing_extra_and_duplicate_frames_are_counted_with_the_first_uids(
    setup: dict[str, Path | str], tmp_path: Path
) -> None:
    test_uids = json.loads(Path(setup["split"]).read_text())["parts"]["test"]["frame_uids"]
    cases = {
        "missing": (test_uids[1:], f"1 frames of the split part are missing, first: {test_uids[0]}"),
        "extra": ([*test_uids, "s09/000000"], None),
        "duplicate": ([*test_uids, test_uids[0]], f"1 duplicate frames, first: {test_uids[0]}"),
    }
    for name, (uids, message) in cases.items():
        if name == "extra":
            with open_dataset(setup["dataset"]) as dataset:
                train_uid = next(uid for uid in dataset.frame_uids() if uid not in test_uids)
            uids, message = [*test_uids, train_uid], f"1 frames are not in the split part, first: {train_uid}"
        submission = write_submission(setup, tmp_path / f"{name}.h5", uids=uids)
        with pytest.raises(SubmissionError, match=message):
            score_submission(setup["dataset"], setup["split"], submission, tmp_path / f"{name}-out")


@pytest.mark.parametrize(("scale", "unit"), [(1e-3, "metres"), (1 / 150.0, "normalised")])
def test_points_that_look_like_metres_or_normalised_units_get_a_hint(
    setup: dict[str, Path | str], tmp_path: Path, scale: float, unit: str
) -> None:
    submission = write_submission(setup, tmp_path / "units.h5", lambda uid, cloud: (cloud * scale).astype(np.float32))
    with pytest.raises(SubmissionError, match=f"look like {unit}"):
        score_submission(setup["dataset"], setup["split"], submission, tmp_path / "out")


def test_a_declared_size_over_the_limit_is_refused_before_reading(
    setup: dict[str, Path | str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(submission_module, "MAX_POINTS", 10)
    with pytest.raises(SubmissionError, match="over the limit of 10"):
        score_submission(
            setup["dataset"], setup["split"], write_submission(setup, tmp_path / "big.h5"), tmp_path / "out"
        )


def test_a_file_that_is_not_hdf5_is_refused(setup: dict[str, Path | str], tmp_path: Path) -> None:
    junk = tmp_path / "junk.h5"
    junk.write_text("predictions, trust me")
    with pytest.raises(SubmissionError, match="not an HDF5 file"):
        score_submission(setup["dataset"], setup["split"], junk, tmp_path / "out")
