"""Format 1.1: truth and pixel classes in the file: written, read (a frame or a session slice), validated, migrated."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from builders import SESSIONS, header, make_frames, write_dataset
from format.builders_1_1 import frames_1_1, header_with_mesh, write_1_1

from softprop_data.errors import MigrationError, RecordError, SchemaError
from softprop_data.format import DatasetWriter, Frame, ViewCloud, open_dataset, validate
from softprop_data.format.migrate import migrate
from softprop_data.records.dataset import PixelClass

FINGERPRINT_OF_THE_1_0_WRITER = "f90e6985d8dca27ac19ecf7e83ff7688fa5eab33e3aa81c12893f040b66841c0"
"""``write_dataset``'s fingerprint as the writer of softprop-data before format 1.1 made it (same bytes, too)."""


@pytest.fixture(scope="module")
def dataset_1_1(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[Frame]]]:
    path = tmp_path_factory.mktemp("format-1.1") / "with-truth.h5"
    return path, write_1_1(path)


def edited(source: Path, target: Path, change: Callable[[h5py.File], None]) -> Path:
    target.write_bytes(source.read_bytes())
    with h5py.File(target, "r+") as file:
        change(file)
    return target


# -- writing --------------------------------------------------------------------------------


def test_a_file_without_truth_or_pixel_classes_is_what_the_1_0_writer_wrote(tmp_path: Path) -> None:
    path = tmp_path / "plain.h5"
    write_dataset(path)
    with h5py.File(path) as file:
        assert file.attrs["schema_version"] == "1.0.0"
        assert file.attrs["fingerprint"] == FINGERPRINT_OF_THE_1_0_WRITER
        names: list[str] = []
        file.visit(names.append)
        assert not [name for name in names if name.endswith(("/truth", "/pixel_class"))]
    assert validate(path) == []


def test_truth_and_pixel_classes_keep_the_fingerprint_and_make_the_file_1_1(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]], tmp_path: Path
) -> None:
    path, _ = dataset_1_1
    without = tmp_path / "without.h5"
    write_1_1(without, with_truth=False)
    plain = tmp_path / "plain.h5"
    write_dataset(plain)
    with open_dataset(path) as full, open_dataset(without) as classes_only, open_dataset(plain) as bare:
        assert full.fingerprint == classes_only.fingerprint == bare.fingerprint == FINGERPRINT_OF_THE_1_0_WRITER
        assert full.schema_version == classes_only.schema_version == (1, 1, 0)
        assert full.has_truth and not classes_only.has_truth
        assert full.truth_source("s01") == "other"  # the dataset's source kind unless the writer is told
    assert validate(path) == [] and validate(without) == []


def test_truth_and_pixel_classes_are_chunked_one_frame_each_with_the_clouds_deflate(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]],
) -> None:
    path, _ = dataset_1_1
    with h5py.File(path) as file:
        points = file["sessions/s01/clouds/kinect0/points"]
        for name in ("sessions/s01/truth/vertices", "sessions/s01/clouds/kinect0/pixel_class"):
            dataset = file[name]
            assert dataset.chunks == (1, *dataset.shape[1:])
            assert (dataset.compression, dataset.compression_opts) == (points.compression, points.compression_opts)
        assert "visibility" not in file["sessions/s01/clouds/kinect0"]  # pixel classes alone where given alone
        assert file["sessions/s01/truth"].attrs["source"] == "other"


def test_what_was_written_reads_back_with_visibility_derived_from_the_pixel_classes(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]],
) -> None:
    path, given = dataset_1_1
    expected = [frame for session in SESSIONS for frame in given[session.id]]
    with open_dataset(path) as dataset:
        for index, frame in enumerate(expected):
            cloud = dataset.view_cloud("kinect0", index)
            assert cloud is not None and cloud.pixel_class is not None and cloud.visibility is not None
            np.testing.assert_array_equal(cloud.pixel_class, frame.clouds["kinect0"].pixel_class)
            np.testing.assert_array_equal(cloud.visibility, frame.clouds["kinect0"].pixel_class == PixelClass.BODY)
            np.testing.assert_array_equal(dataset.truth(index), frame.truth)
            np.testing.assert_array_equal(dataset.frame(index).truth, frame.truth)
            other = dataset.view_cloud("kinect1", index)
            assert other is None or (other.pixel_class is None and other.visibility is None)


def test_a_session_slice_reads_what_frame_by_frame_reads(dataset_1_1: tuple[Path, dict[str, list[Frame]]]) -> None:
    path, _ = dataset_1_1
    with open_dataset(path) as dataset:
        for session in dataset.sessions:
            frames = dataset.session_range(session)
            for view in dataset.views:
                for colors in (False, True):
                    bulk = dataset.view_clouds(view, session, 1, len(frames), colors=colors)
                    single = [dataset.view_cloud(view, index) for index in frames[1:]]
                    assert len(bulk) == len(single)
                    for read, one in zip(bulk, single, strict=True):
                        assert (read is None) == (one is None)
                        if read is None or one is None:
                            continue
                        for field in ("points", "visibility", "pixel_class") + (("colors",) if colors else ()):
                            np.testing.assert_array_equal(getattr(read, field), getattr(one, field))
                        assert colors or read.colors is None
            block = dataset.truth_block(session, 0, len(frames))
            assert block is not None
            vertices, present = block
            assert vertices.dtype == np.float32 and present.all()
            for offset, index in enumerate(frames):
                np.testing.assert_array_equal(vertices[offset], dataset.truth(index))
        assert dataset.view_clouds("kinect0", "s02", 2, 2) == []


def test_session_poses_are_every_frames_matrix_and_flag_or_none(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]],
) -> None:
    path, _ = dataset_1_1
    with open_dataset(path) as dataset:
        poses = dataset.session_poses("s01")
        assert poses is not None
        matrices, valid = poses
        assert matrices.shape == (4, 4, 4) and valid.tolist() == [True, True, False, True]
        for local, index in enumerate(dataset.session_range("s01")):
            pose = dataset.pose(index)
            assert pose is not None
            np.testing.assert_array_equal(matrices[local], pose.matrix)
        assert dataset.session_poses("s02") is None


def _one_frame(path: Path, frame: Frame, *, mesh: bool = True) -> None:
    given = header_with_mesh() if mesh else header()
    with DatasetWriter(path, **given) as writer:
        writer.write_session(SESSIONS[0], [frame])


def _good() -> Frame:
    return frames_1_1(0, 1, with_pose=False)[0]


def _with_classes(classes: Any) -> Frame:
    frame = _good()
    return dataclasses.replace(
        frame, clouds={**frame.clouds, "kinect0": dataclasses.replace(frame.clouds["kinect0"], pixel_class=classes)}
    )


@pytest.mark.parametrize(
    ("frame", "mesh", "message"),
    [
        (_with_classes(np.zeros((3, 3), np.uint8)), True, r"view 'kinect0' pixel_class has shape \(3, 3\).*\(12, 16\)"),
        (_with_classes(np.zeros((12, 16), np.int64)), True, "pixel_class .* dtype int64; give a .* uint8"),
        (_with_classes(np.full((12, 16), 4, np.uint8)), True, "pixel_class holds 4; give PixelClass values"),
        (dataclasses.replace(_good(), truth=np.zeros((49, 3))), True, r"truth .* shape \(49, 3\).*\(50, 3\)"),
        (dataclasses.replace(_good(), truth=np.full((50, 3), np.nan)), True, "truth .* NaN"),
        (_good(), False, "truth needs the body's mesh.*rest_faces"),
    ],
)
def test_bad_truth_and_pixel_classes_are_refused_naming_the_frame(
    tmp_path: Path, frame: Frame, mesh: bool, message: str
) -> None:
    with pytest.raises(RecordError, match=message) as raised:
        _one_frame(tmp_path / "bad.h5", frame, mesh=mesh)
    assert "frame s01/000000" in str(raised.value)
    assert not (tmp_path / "bad.h5").exists()


def test_truth_and_pixel_classes_are_all_or_nothing(tmp_path: Path) -> None:
    first, second = frames_1_1(0, 2, with_pose=False)
    for changed, what in (
        (dataclasses.replace(second, truth=None), "truth given in some frames"),
        (
            dataclasses.replace(
                second,
                clouds={**second.clouds, "kinect0": dataclasses.replace(second.clouds["kinect0"], pixel_class=None)},
            ),
            "pixel_class given in some present frames",
        ),
    ):
        with pytest.raises(RecordError, match=what), DatasetWriter(tmp_path / "x.h5", **header_with_mesh()) as writer:
            writer.write_session(SESSIONS[0], [first, changed])


def test_held_out_truth_is_stored_as_zeros_and_read_as_none(tmp_path: Path) -> None:
    first, second = frames_1_1(0, 2, with_pose=False)
    path = tmp_path / "held.h5"
    with DatasetWriter(path, **header_with_mesh()) as writer, writer.session(SESSIONS[0]) as session:
        session.append(first)
        session.append(dataclasses.replace(second, truth=None), truth_held_out=True)
    assert validate(path) == []
    with open_dataset(path) as dataset:
        block = dataset.truth_block("s01", 0, 2)
        assert block is not None and block[1].tolist() == [True, False] and not block[0][1].any()
        assert dataset.truth(1) is None


# -- hostile files ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "read", "message"),
    [
        (
            lambda file: _replace(file, "sessions/s01/clouds/kinect0/pixel_class", np.zeros((4, 12, 15), np.uint8)),
            lambda dataset: dataset.view_cloud("kinect0", 0),
            r"/sessions/s01/clouds/kinect0/pixel_class is a mask of the wrong shape: uint8 \(4, 12, 15\), not "
            r"\(4, 12, 16\)",
        ),
        (
            lambda file: file["sessions/s01/clouds/kinect0/pixel_class"].__setitem__((1, 0, 0), 9),
            lambda dataset: dataset.view_clouds("kinect0", "s01", 0, 4),
            r"/sessions/s01/clouds/kinect0/pixel_class\[1\] holds pixel class 9",
        ),
        (
            lambda file: file["sessions/s02/truth/vertices"].__setitem__((2, 0, 0), np.nan),
            lambda dataset: dataset.truth_block("s02", 0, 3),
            r"/sessions/s02/truth/vertices holds NaN or infinite values in frame s02/000002",
        ),
        (
            lambda file: _replace(file, "sessions/s02/truth/vertices", np.zeros((3, 49, 3), np.float32)),
            lambda dataset: dataset.truth(4),
            r"/sessions/s02/truth/vertices is float32 \(3, 49, 3\), not \(3, 50, 3\)",
        ),
        (
            lambda file: file["sessions/s01/pose/matrix"].__setitem__((1, 0, 0), 2.0),
            lambda dataset: dataset.session_poses("s01"),
            r"/sessions/s01/pose/matrix\[1\] has a rotation",
        ),
    ],
)
def test_a_damaged_member_is_one_line_naming_the_file_and_its_hdf5_path(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]], tmp_path: Path, change: Any, read: Any, message: str
) -> None:
    path = edited(dataset_1_1[0], tmp_path / "damaged.h5", change)
    with open_dataset(path) as dataset, pytest.raises(SchemaError, match=message) as raised:
        read(dataset)
    assert str(raised.value).startswith(str(path)) and "\n" not in str(raised.value)


def _replace(file: h5py.File, name: str, data: np.ndarray) -> None:
    del file[name]
    file.create_dataset(name, data=data)


# -- validate -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "location", "message"),
    [
        (
            lambda file: file["sessions/s01/clouds/kinect0/pixel_class"].__setitem__((2, 3, 3), 7),
            "/sessions/s01/clouds/kinect0/pixel_class[2]",
            "holds 7; classes are 0..3",
        ),
        (
            lambda file: _replace(file, "sessions/s01/clouds/kinect0/pixel_class", np.zeros((4, 12, 16), np.int16)),
            "/sessions/s01/clouds/kinect0/pixel_class",
            "has dtype int16, expected uint8",
        ),
        (lambda file: file["body"].__delitem__("rest_faces"), "/sessions/s01/truth", "needs /body/rest_faces"),
        (
            lambda file: file["sessions/s01/truth/vertices"].__setitem__((0, 0, 0), np.inf),
            "/sessions/s01/truth/vertices",
            "NaN or infinite",
        ),
        (
            lambda file: file["sessions/s01/truth/present"].__setitem__(1, False),
            "/sessions/s01/truth/vertices[1]",
            "held-out truth is stored as zeros",
        ),
        (
            lambda file: file.attrs.__setitem__("schema_version", "1.0.0"),
            "/@schema_version",
            "holds format 1.1 members",
        ),
        (
            lambda file: _replace(file, "sessions/s02/truth/present", np.ones(2, np.bool_)),
            "/sessions/s02/truth/present",
            "along F",
        ),
    ],
)
def test_validate_checks_the_1_1_members(
    dataset_1_1: tuple[Path, dict[str, list[Frame]]], tmp_path: Path, change: Any, location: str, message: str
) -> None:
    path = edited(dataset_1_1[0], tmp_path / "edited.h5", change)
    problems = validate(path, check_fingerprint=False)
    assert problems and problems[0].location == location, problems
    assert all(message in problem.message for problem in problems), problems


def test_pixel_classes_of_an_absent_view_must_be_zero(tmp_path: Path) -> None:
    first, second = frames_1_1(0, 2, with_pose=False)
    absent = dataclasses.replace(second, clouds={"kinect1": ViewCloud(np.ones((3, 3), np.float32))})
    path = tmp_path / "absent.h5"
    with DatasetWriter(path, **header_with_mesh()) as writer:
        writer.write_session(SESSIONS[0], [first, absent])
    assert validate(path) == []
    with h5py.File(path, "r+") as file:
        file["sessions/s01/clouds/kinect0/pixel_class"][1, 0, 0] = 1
    assert [(problem.location, problem.message) for problem in validate(path)] == [
        ("/sessions/s01/clouds/kinect0/pixel_class[1]", "is not all 0 in a frame where the view is absent")
    ]


# -- migrate ------------------------------------------------------------------------------


def test_migrate_gives_a_1_0_file_pixel_classes_from_its_masks_and_keeps_everything_else(
    dataset_path: Path, tmp_path: Path
) -> None:
    output = tmp_path / "migrated.h5"
    result = migrate(dataset_path, output)
    assert (result.from_version, result.to_version) == ("1.0.0", "1.1.0")
    assert validate(output) == []
    with open_dataset(dataset_path) as old, open_dataset(output) as new:
        assert new.schema_version == (1, 1, 0) and new.fingerprint == old.fingerprint
        for index in range(len(old)):
            before, after = old.frame(index), new.frame(index)
            assert before.clouds.keys() == after.clouds.keys()
            for view, cloud in before.clouds.items():
                moved = after.clouds[view]
                np.testing.assert_array_equal(moved.points, cloud.points)
                if cloud.visibility is None:
                    assert moved.pixel_class is None
                    continue
                np.testing.assert_array_equal(moved.visibility, cloud.visibility)
                expected = np.where(cloud.visibility, PixelClass.BODY, PixelClass.UNKNOWN)
                np.testing.assert_array_equal(moved.pixel_class, expected)
    with h5py.File(output) as file:
        classes = file["sessions/s01/clouds/kinect0/pixel_class"]
        assert classes.chunks == (1, 12, 16) and classes.compression == "gzip"
    with open_dataset(output) as new:
        assert "pixel_class" not in new.cloud_members("s01", "kinect1")


def test_migrate_makes_absent_frames_background(tmp_path: Path) -> None:
    first, second = make_frames(0, 2, with_pose=False)
    path = tmp_path / "absent.h5"
    with DatasetWriter(path, **header()) as writer:
        writer.write_session(
            SESSIONS[0], [first, dataclasses.replace(second, clouds={"kinect1": second.clouds["kinect1"]})]
        )
    migrate(path, tmp_path / "new.h5")
    with h5py.File(tmp_path / "new.h5") as file:
        assert not file["sessions/s01/clouds/kinect0/pixel_class"][1].any()


def test_a_1_1_file_is_already_current(dataset_1_1: tuple[Path, dict[str, list[Frame]]], tmp_path: Path) -> None:
    with pytest.raises(MigrationError, match=r"1\.1\.0 is current; nothing to migrate"):
        migrate(dataset_1_1[0], tmp_path / "out.h5")
    assert not (tmp_path / "out.h5").exists()


def test_an_invalid_1_0_file_is_refused_before_migrating(dataset_path: Path, tmp_path: Path) -> None:
    with h5py.File(dataset_path, "r+") as file:
        file["sessions/s01/clouds/kinect0/offsets"][1] = 10_000
    with pytest.raises(MigrationError, match=r"is not a valid softprop file .*offsets"):
        migrate(dataset_path, tmp_path / "out.h5")
    assert not (tmp_path / "out.h5").exists()
