"""export-public: a valid public file without the test clouds, the labels apart, and equal scores from the two."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from leaderboard.board_builders import Scene, make_scene, write_submission

from softprop_data.cli import main
from softprop_data.format import open_dataset, validate
from softprop_data.leaderboard.public import export_public
from softprop_data.scoring.labels import LabelsError
from softprop_data.scoring.score import score_submission


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("public"))


@pytest.fixture(scope="module")
def exported(scene: Scene) -> tuple[Path, Path]:
    public, labels = scene.root / "public.h5", scene.root / "labels.h5"
    export_public(scene.dataset, scene.split, public, labels)
    return public, labels


def _test_uids(scene: Scene) -> list[str]:
    return list(json.loads(scene.split.read_text())["parts"]["test"]["frame_uids"])


def test_the_public_file_is_valid_and_its_test_frames_keep_images_but_lose_clouds(
    scene: Scene, exported: tuple[Path, Path]
) -> None:
    public, _ = exported
    assert validate(public) == []
    hidden = set(_test_uids(scene))
    with open_dataset(scene.dataset) as full, open_dataset(public) as shown:
        assert shown.frame_uids() == full.frame_uids()
        assert shown.attrs["full_fingerprint"] == full.fingerprint and shown.fingerprint != full.fingerprint
        for index, uid in enumerate(full.frame_uids()):
            for camera, image in full.images(index).items():
                np.testing.assert_array_equal(shown.images(index)[camera], image)
            for view in full.views:
                if uid in hidden:
                    assert shown.view_cloud(view, index) is None
                else:
                    expected, kept = full.cloud(view, index), shown.cloud(view, index)
                    assert (expected is None) == (kept is None)
                    if expected is not None and kept is not None:
                        np.testing.assert_array_equal(kept, expected)


def test_the_labels_hold_the_test_clouds_the_fingerprint_and_the_occlusion_masks(
    scene: Scene, exported: tuple[Path, Path]
) -> None:
    _, labels = exported
    with h5py.File(labels, "r") as file, open_dataset(scene.dataset) as full:
        assert file.attrs["dataset_fingerprint"] == full.fingerprint
        assert sorted(file["frame_uid"].asstr()[()]) == sorted(_test_uids(scene))
        assert file["views/kinect0/visibility"].shape[0] == len(_test_uids(scene))
        assert file["views/kinect0/points"].shape[0] > 0


def _score(
    scene: Scene, dataset: Path, submission: Path, output: Path, labels: Path | None = None
) -> dict[str, object]:
    score_submission(dataset, scene.split, submission, output, labels=labels)
    return dict(json.loads((output / "results.json").read_text()))


def test_scoring_public_plus_labels_equals_scoring_the_full_file(
    scene: Scene, exported: tuple[Path, Path], tmp_path: Path
) -> None:
    public, labels = exported
    submission = write_submission(scene, tmp_path / "pred.h5", shift_mm=2.0)
    full = _score(scene, scene.dataset, submission, tmp_path / "full")
    joined = _score(scene, public, submission, tmp_path / "joined", labels)
    assert joined == full
    assert "visible_hausdorff_mm" in full
    assert (tmp_path / "joined" / "per_frame.csv").read_text() == (tmp_path / "full" / "per_frame.csv").read_text()


def test_the_score_command_takes_labels(scene: Scene, exported: tuple[Path, Path], tmp_path: Path) -> None:
    public, labels = exported
    submission = write_submission(scene, tmp_path / "pred.h5")
    arguments = ["score", str(public), "--split", str(scene.split), "--submission", str(submission)]
    result = CliRunner().invoke(main, [*arguments, "--labels", str(labels), "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["hausdorff_mm"]["max"] == 0.0


def test_scoring_a_public_file_without_its_labels_is_refused(
    scene: Scene, exported: tuple[Path, Path], tmp_path: Path
) -> None:
    public, _ = exported
    with pytest.raises(LabelsError, match="--labels"):
        score_submission(public, scene.split, write_submission(scene, tmp_path / "p.h5"), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_labels_of_another_public_file_are_refused(scene: Scene, exported: tuple[Path, Path], tmp_path: Path) -> None:
    _, labels = exported
    with pytest.raises(LabelsError, match="written together with this public file"):
        score_submission(
            scene.dataset, scene.split, write_submission(scene, tmp_path / "p.h5"), tmp_path / "out", labels=labels
        )


def test_the_export_command_writes_both_files_and_refuses_to_overwrite(scene: Scene, tmp_path: Path) -> None:
    public, labels = tmp_path / "p.h5", tmp_path / "l.h5"
    arguments = ["export-public", str(scene.dataset), "--split", str(scene.split), "-o", str(public)]
    result = CliRunner().invoke(main, [*arguments, "--labels-out", str(labels), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["hidden_frames"] == len(_test_uids(scene)) and labels.is_file()
    again = CliRunner().invoke(main, [*arguments, "--labels-out", str(labels)])
    assert again.exit_code == 2 and "already exists" in again.output


def test_a_model_author_runs_a_baseline_on_the_public_file_and_it_scores_like_the_full_file(
    scene: Scene, exported: tuple[Path, Path], tmp_path: Path
) -> None:
    from softprop_data.baselines import run_baseline

    public, labels = exported
    on_public, on_full = tmp_path / "public-knn.h5", tmp_path / "full-knn.h5"
    run_baseline("knn", public, scene.split, on_public)
    run_baseline("knn", scene.dataset, scene.split, on_full)
    from_public = _score(scene, public, on_public, tmp_path / "public", labels)
    from_full = _score(scene, scene.dataset, on_full, tmp_path / "full")
    for metric in ("hausdorff_mm", "chamfer_mm", "visible_hausdorff_mm", "relative_error"):
        assert from_public[metric] == from_full[metric]
    assert (tmp_path / "public" / "per_frame.csv").read_text() == (tmp_path / "full" / "per_frame.csv").read_text()


# -- format 1.1: truth and pixel classes ------------------------------------------------------


@pytest.fixture(scope="module")
def exported_1_1(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, Path]:
    """A 1.1 dataset (truth, pixel classes on kinect0), a split hiding one whole session and half of the other."""
    from format.builders_1_1 import write_1_1

    from softprop_data.splits import make_split, write_manifest

    root = tmp_path_factory.mktemp("public-1.1")
    dataset, split = root / "full.h5", root / "split.json"
    write_1_1(dataset)
    write_manifest(make_split(dataset, "random", ratio=(1.0, 1.0), leakage=False), split)
    public, labels = root / "public.h5", root / "labels.h5"
    export_public(dataset, split, public, labels)
    return dataset, split, public, labels


def _hidden(split: Path) -> set[str]:
    return set(json.loads(split.read_text())["parts"]["test"]["frame_uids"])


def test_the_public_file_keeps_training_truth_and_holds_out_the_test_frames_truth_and_pixel_classes(
    exported_1_1: tuple[Path, Path, Path, Path],
) -> None:
    dataset, split, public, _ = exported_1_1
    hidden = _hidden(split)
    assert validate(public) == []
    with open_dataset(dataset) as full, open_dataset(public) as shown:
        assert shown.schema_version == (1, 1, 0) and shown.has_truth
        for index, uid in enumerate(full.frame_uids()):
            if uid in hidden:
                assert shown.truth(index) is None and all(shown.view_cloud(view, index) is None for view in full.views)
            else:
                np.testing.assert_array_equal(shown.truth(index), full.truth(index))
                kept = shown.view_cloud("kinect0", index)
                assert kept is not None and kept.pixel_class is not None
        block = shown.truth_block("s02", 0, 3)  # the whole session is hidden: held out, stored as zeros
        assert block is not None and not block[1].any() and not block[0].any()
        assert "visibility" not in shown.cloud_members("s01", "kinect0")  # derived masks are not stored
    with h5py.File(public) as file:
        classes = file["sessions/s01/clouds/kinect0/pixel_class"]
        for local in (0, 2):  # s01's hidden frames
            assert not classes[local].any()


def test_the_labels_hold_the_hidden_truth_and_pixel_classes_as_labels_1_1(
    exported_1_1: tuple[Path, Path, Path, Path],
) -> None:
    dataset, split, _, labels = exported_1_1
    with h5py.File(labels) as file, open_dataset(dataset) as full:
        rows = len(_hidden(split))
        assert file.attrs["schema_version"] == "1.1.0"
        assert file["truth/vertices"].shape == (rows, len(full.body.rest_shape), 3)
        assert file["truth/present"][()].all()
        assert file["views/kinect0/pixel_class"].shape == (rows, 12, 16)
        assert "visibility" not in file["views/kinect0"] and "pixel_class" not in file["views/kinect1"]


def test_public_plus_labels_reads_every_array_of_every_frame_as_the_full_file(
    exported_1_1: tuple[Path, Path, Path, Path],
) -> None:
    from softprop_data.scoring.labels import open_scored_dataset

    dataset, _, public, labels = exported_1_1
    with open_dataset(dataset) as full, open_scored_dataset(public, labels) as joined:
        assert joined.fingerprint == full.fingerprint and joined.has_truth
        for index in range(len(full)):
            np.testing.assert_array_equal(joined.truth(index), full.truth(index))
            for view in full.views:
                _assert_same_cloud(joined.view_cloud(view, index), full.view_cloud(view, index), colors=True)
        for session in full.sessions:
            frames = full.session_frame_count(session)
            for start, stop in ((0, frames), (1, frames)):
                expected, got = full.truth_block(session, start, stop), joined.truth_block(session, start, stop)
                assert expected is not None and got is not None
                np.testing.assert_array_equal(got[0], expected[0])
                np.testing.assert_array_equal(got[1], expected[1])
                for view in full.views:
                    for colors in (False, True):
                        both = zip(
                            joined.view_clouds(view, session, start, stop, colors=colors),
                            full.view_clouds(view, session, start, stop, colors=colors),
                            strict=True,
                        )
                        for got_cloud, expected_cloud in both:
                            _assert_same_cloud(got_cloud, expected_cloud, colors=colors)
            assert joined.session_poses(session) is not None or full.session_poses(session) is None


def _assert_same_cloud(got: object, expected: object, *, colors: bool) -> None:
    assert (got is None) == (expected is None)
    if got is None or expected is None:
        return
    for field in ("points", "visibility", "pixel_class") + (("colors",) if colors else ()):
        left, right = getattr(got, field), getattr(expected, field)
        assert (left is None) == (right is None), field
        if left is not None:
            np.testing.assert_array_equal(left, right)
            assert left.dtype == right.dtype


def test_labels_1_0_are_still_read_and_a_newer_major_is_refused(
    scene: Scene, exported: tuple[Path, Path], tmp_path: Path
) -> None:
    from softprop_data.scoring.labels import open_scored_dataset

    public, labels = exported
    for version, readable in (("1.0.0", True), ("2.0.0", False)):
        old = tmp_path / f"labels-{version}.h5"
        old.write_bytes(labels.read_bytes())
        with h5py.File(old, "r+") as file:
            file.attrs["schema_version"] = version
        if not readable:
            with pytest.raises(LabelsError, match="upgrade softprop-data"):
                open_scored_dataset(public, old)
            continue
        with open_scored_dataset(public, old) as joined, open_dataset(scene.dataset) as full:
            for index in range(len(full)):
                _assert_same_cloud(joined.view_cloud("kinect0", index), full.view_cloud("kinect0", index), colors=True)
