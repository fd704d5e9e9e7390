"""validate(): every problem in a file, each naming where it is."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from softprop_data.errors import DatasetError, IncompleteDatasetError, VersionError
from softprop_data.format import open_dataset, validate


def corrupt(path: Path, change: Callable[[h5py.File], None]) -> Path:
    with h5py.File(path, "r+") as file:
        change(file)
    return path


def locations(path: Path) -> list[str]:
    return [problem.location for problem in validate(path)]


def test_a_file_straight_from_the_writer_is_valid(dataset_path: Path) -> None:
    assert validate(dataset_path) == []


def test_every_problem_is_reported_not_just_the_first(dataset_path: Path) -> None:
    def several(file: h5py.File) -> None:
        del file["body/prototype"]
        file["sessions/s02/time_ns"][1] = file["sessions/s02/time_ns"][0]
        file["sessions/s01"].attrs["deformation"] = "wobbly"

    problems = validate(corrupt(dataset_path, several))
    where = [problem.location for problem in problems]
    assert "/body/prototype" in where
    assert "/sessions/s02/time_ns" in where
    assert "/sessions/s01/@deformation" in where
    assert all(str(problem).startswith(f"{dataset_path}: ") for problem in problems)


def test_a_missing_required_dataset_is_named(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file.__delitem__("sessions/s01/clouds/kinect1/offsets"))
    problems = validate(dataset_path)
    assert [problem.location for problem in problems] == ["/sessions/s01/clouds/kinect1/offsets"]
    assert "required dataset is missing" in problems[0].message


def test_offsets_that_run_past_the_points_are_found(dataset_path: Path) -> None:
    def past_end(file: h5py.File) -> None:
        offsets = file["sessions/s01/clouds/kinect0/offsets"]
        offsets[-1] = offsets[-1] + 5

    problems = validate(corrupt(dataset_path, past_end))
    assert any(p.location == "/sessions/s01/clouds/kinect0/offsets" and "must end at P" in p.message for p in problems)


def test_decreasing_offsets_are_found(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s01/clouds/kinect0/offsets"].__setitem__(2, 0))
    assert any("non-decreasing" in problem.message for problem in validate(dataset_path))


def test_nan_points_are_found(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s02/clouds/kinect0/points"].__setitem__(3, [np.nan, 0.0, 0.0]))
    problems = validate(dataset_path)
    assert any(p.location == "/sessions/s02/clouds/kinect0/points" and "NaN" in p.message for p in problems)


def test_timestamps_that_do_not_increase_are_found(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s01/time_ns"].__setitem__(3, 0))
    problems = validate(dataset_path)
    assert any(p.location == "/sessions/s01/time_ns" and "does not increase at index 3" in p.message for p in problems)


def test_a_rotation_that_is_not_orthonormal_is_found(dataset_path: Path) -> None:
    def skew(file: h5py.File) -> None:
        pose = file["cameras/internal/cam1/pose"]
        matrix = pose[()]
        matrix[0, 0] *= 1.1
        pose[...] = matrix

    problems = validate(corrupt(dataset_path, skew))
    assert any(p.location == "/cameras/internal/cam1/pose" and "not orthonormal" in p.message for p in problems)


def test_a_valid_body_pose_must_be_rigid_but_an_unmeasured_one_need_not_be(dataset_path: Path) -> None:
    with h5py.File(dataset_path) as file:
        assert not file["sessions/s01/pose/valid"][2]  # the builder marks frame 2 as unmeasured
    corrupt(dataset_path, lambda file: file["sessions/s01/pose/matrix"].__setitem__(2, np.zeros((4, 4))))
    assert validate(dataset_path) == []
    corrupt(dataset_path, lambda file: file["sessions/s01/pose/matrix"].__setitem__(1, np.zeros((4, 4))))
    assert "/sessions/s01/pose/matrix[1]" in locations(dataset_path)


def test_changed_content_fails_the_fingerprint(dataset_path: Path) -> None:
    def flip_pixel(file: h5py.File) -> None:
        images = file["sessions/s02/images/cam0"]
        frame = images[1]
        frame[0, 0, 0] ^= 0xFF
        images[1] = frame

    problems = validate(corrupt(dataset_path, flip_pixel))
    assert [problem.location for problem in problems] == ["/@fingerprint"]
    assert validate(dataset_path, check_fingerprint=False) == []


def test_an_unset_complete_flag_means_the_writer_crashed(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file.attrs.__setitem__("complete", False))
    problems = validate(dataset_path)
    assert [problem.location for problem in problems] == ["/@complete"]
    with pytest.raises(IncompleteDatasetError, match="writer did not finish"):
        open_dataset(dataset_path)


def test_a_newer_schema_version_asks_for_an_upgrade(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file.attrs.__setitem__("schema_version", "1.2.0"))
    problems = validate(dataset_path)
    assert len(problems) == 1 and "upgrade softprop-data" in problems[0].message
    with pytest.raises(VersionError, match="upgrade softprop-data"):
        open_dataset(dataset_path)


def test_a_newer_patch_version_is_still_read(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file.attrs.__setitem__("schema_version", "1.0.7"))
    assert validate(dataset_path) == []


def test_an_older_major_version_names_the_migrate_command(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file.attrs.__setitem__("schema_version", "0.9.0"))
    (problem,) = validate(dataset_path)
    assert f"softprop-data migrate {dataset_path} -o <new file>" in problem.message


def test_a_truncated_file_is_one_problem(dataset_path: Path) -> None:
    data = dataset_path.read_bytes()
    dataset_path.write_bytes(data[: len(data) // 2])
    problems = validate(dataset_path)
    assert len(problems) == 1
    assert "truncated or damaged" in problems[0].message
    with pytest.raises(DatasetError, match="truncated or damaged"):
        open_dataset(dataset_path)


def test_a_file_that_is_not_hdf5_is_one_problem(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("not a dataset\n")
    (problem,) = validate(path)
    assert "not an HDF5 file" in problem.message


def test_an_hdf5_file_of_another_kind_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as file:
        file["x"] = [1, 2, 3]
    assert locations(path) == ["/@schema"]


def test_image_shape_must_match_the_camera_resolution(dataset_path: Path) -> None:
    def shrink(file: h5py.File) -> None:
        file["cameras/internal/cam0/resolution"][...] = [4, 3]

    problems = validate(corrupt(dataset_path, shrink))
    assert any(p.location == "/sessions/s01/images/cam0" and "along H" in p.message for p in problems)


def test_order_attributes_must_name_the_groups(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions"].attrs.__setitem__("order", ["s01"]))
    assert "/sessions/@order" in locations(dataset_path)


def test_an_absent_view_must_own_no_points(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s01/clouds/kinect0/present"].__setitem__(0, False))
    assert "/sessions/s01/clouds/kinect0/present[0]" in locations(dataset_path)


def test_frame_uids_follow_the_session_and_index(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s02/frame_uid"].__setitem__(1, "s02/000009"))
    assert "/sessions/s02/frame_uid[1]" in locations(dataset_path)


def test_tag_ids_must_be_comma_separated_numbers(dataset_path: Path) -> None:
    corrupt(dataset_path, lambda file: file["sessions/s01/pose/tags_seen"].__setitem__(0, "a,b"))
    assert "/sessions/s01/pose/tags_seen[0]" in locations(dataset_path)


def test_an_absent_view_marks_no_visible_pixels(tmp_path: Path) -> None:
    import dataclasses

    from builders import SESSIONS, header, make_frames

    from softprop_data.format import DatasetWriter

    frames = make_frames(0, 3, with_pose=False)
    frames[1] = dataclasses.replace(frames[1], clouds={"kinect1": frames[1].clouds["kinect1"]})
    path = tmp_path / "absent.h5"
    with DatasetWriter(path, **header()) as writer:
        writer.write_session(SESSIONS[0], frames)
    assert validate(path) == []

    def mark(file: h5py.File) -> None:
        visibility = file["sessions/s01/clouds/kinect0/visibility"]
        frame = visibility[1]
        frame[0, 0] = True
        visibility[1] = frame

    corrupt(path, mark)
    assert "/sessions/s01/clouds/kinect0/visibility[1]" in locations(path)


@pytest.mark.parametrize(
    ("change", "location"),
    [
        (lambda file: file["body/rest_faces"].__setitem__(0, [0, 1, 999]), "/body/rest_faces"),
        (
            lambda file: file["cameras/internal/cam0/intrinsics"].__setitem__(0, [0.0, 0.0, 4.0]),
            "/cameras/internal/cam0/intrinsics",
        ),
        (lambda file: file["sessions/s01"].attrs.__setitem__("date", "last tuesday"), "/sessions/s01/@date"),
        (lambda file: file["sessions/s01/time_ns"].__setitem__(0, -5), "/sessions/s01/time_ns"),
    ],
)
def test_values_a_reader_would_trip_on_are_found(
    dataset_path: Path, change: Callable[[h5py.File], None], location: str
) -> None:
    def add_faces(file: h5py.File) -> None:
        file["body/rest_faces"] = np.array([[0, 1, 2], [1, 2, 3]], dtype=np.int32)

    corrupt(dataset_path, add_faces)
    corrupt(dataset_path, change)
    assert location in locations(dataset_path)
