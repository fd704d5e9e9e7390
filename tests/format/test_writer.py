"""DatasetWriter: what goes in comes back out, and bad records never reach the file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import h5py
import numpy as np
import pytest
from builders import CAMERA_SIZE, SESSIONS, header, make_frames, rigid, write_dataset

from softprop_data.errors import OutputExistsError, RecordError
from softprop_data.format import DatasetWriter, EncodedImage, Frame, SessionInfo, ViewCloud, open_dataset, validate
from softprop_data.format.imagecodec import encode_image


def assert_frames_equal(read: Frame, given: Frame) -> None:
    assert read.time_ns == given.time_ns
    assert read.images.keys() == given.images.keys()
    for camera, image in given.images.items():
        np.testing.assert_array_equal(read.images[camera], image)
    assert read.clouds.keys() == given.clouds.keys()
    for view, cloud in given.clouds.items():
        np.testing.assert_array_equal(read.clouds[view].points, cloud.points)
        for field in ("colors", "visibility"):
            expected = getattr(cloud, field)
            if expected is None:
                assert getattr(read.clouds[view], field) is None
            else:
                np.testing.assert_array_equal(getattr(read.clouds[view], field), expected)
    if given.pose is None:
        assert read.pose is None
    else:
        assert read.pose is not None
        assert read.pose.valid == given.pose.valid
        assert read.pose.source == given.pose.source
        assert read.pose.tags_seen == given.pose.tags_seen
        if given.pose.valid:
            np.testing.assert_allclose(read.pose.matrix, given.pose.matrix)


def test_two_session_round_trip_reads_back_equal_and_validates(tmp_path: Path) -> None:
    path = tmp_path / "round-trip.h5"
    given = write_dataset(path)

    assert validate(path) == []
    with open_dataset(path) as dataset:
        assert list(dataset.sessions.values()) == given["sessions"]
        assert list(dataset.cameras) == ["cam0", "cam1"]
        assert list(dataset.views) == ["kinect0", "kinect1"]
        assert dataset.body.name == given["body"].name and dataset.body.size_mm == given["body"].size_mm
        np.testing.assert_array_equal(dataset.body.prototype, given["body"].prototype)
        np.testing.assert_array_equal(dataset.normalization.center, given["normalization"].center)
        for read, expected in zip(dataset.cameras.values(), given["cameras"], strict=True):
            assert read.resolution == expected.resolution
            np.testing.assert_array_equal(read.pose, expected.pose)
            np.testing.assert_array_equal(read.intrinsics, expected.intrinsics)
        for read_view, expected_view in zip(dataset.views.values(), given["views"], strict=True):
            assert read_view.registration == expected_view.registration
            assert read_view.depth_scale_mm == expected_view.depth_scale_mm
            np.testing.assert_array_equal(read_view.extrinsics, expected_view.extrinsics)

        expected_frames = [frame for session in SESSIONS for frame in given["frames"][session.id]]
        assert len(dataset) == len(expected_frames) == 7
        for index, expected in enumerate(expected_frames):
            assert_frames_equal(dataset.frame(index), expected)
        assert dataset.frame_uids()[:2] == ["s01/000000", "s01/000001"]
        assert dataset.index_of("s02/000000") == 4
        assert dataset.frame_ref(5).session == "s02" and dataset.frame_ref(5).local_index == 1
        assert dataset.cloud("kinect1", 0) is None
        assert dataset.pose(4) is None  # session s02 stores no pose


def test_each_image_frame_is_its_own_chunk_with_a_standard_filter(dataset_path: Path) -> None:
    width, height = CAMERA_SIZE
    with h5py.File(dataset_path) as file:
        images = file["sessions/s01/images/cam0"]
        assert images.chunks == (1, height, width, 3)
        assert images.compression == "gzip"
        assert images.attrs["encoding"] == "raw"


def test_png_images_round_trip_losslessly(tmp_path: Path) -> None:
    path = tmp_path / "png.h5"
    given = write_dataset(path, image_encoding="png")
    assert validate(path) == []
    with open_dataset(path) as dataset:
        np.testing.assert_array_equal(dataset.images(0)["cam1"], given["frames"]["s01"][0].images["cam1"])


def test_jpeg_bytes_of_the_chosen_encoding_are_stored_as_given(tmp_path: Path) -> None:
    frames = make_frames(0, 2, with_pose=False)
    jpeg = encode_image(frames[0].images["cam0"], "jpeg")
    frames[0] = dataclasses.replace(frames[0], images={**frames[0].images, "cam0": EncodedImage(jpeg, "jpeg")})
    path = tmp_path / "jpeg.h5"
    with DatasetWriter(path, image_encoding="jpeg", **header()) as writer:
        writer.write_session(SESSIONS[0], frames)
    with open_dataset(path) as dataset:
        assert dataset.stored_images(0)[0] == ("cam0", ("jpeg", jpeg))
        assert dataset.images(1)["cam1"].shape == (CAMERA_SIZE[1], CAMERA_SIZE[0], 3)
    assert validate(path) == []


def test_an_error_inside_the_writer_leaves_no_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    with pytest.raises(RuntimeError), DatasetWriter(path, **header()) as writer:
        writer.write_session(SESSIONS[0], make_frames(0, 2, with_pose=False))
        raise RuntimeError("converter crashed")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rewrite_keeps_the_previous_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    write_dataset(path)
    before = path.read_bytes()
    bad = make_frames(0, 2, with_pose=False)
    bad[1] = dataclasses.replace(bad[1], time_ns=bad[0].time_ns)
    with pytest.raises(RecordError), DatasetWriter(path, overwrite=True, **header()) as writer:
        writer.write_session(SESSIONS[0], bad)
    assert path.read_bytes() == before
    assert sorted(item.name for item in tmp_path.iterdir()) == ["out.h5"]


def test_an_existing_destination_is_refused_unless_overwrite_and_then_replaced(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    path.write_bytes(b"previous")
    with pytest.raises(OutputExistsError, match=r"out\.h5 already exists; pass --overwrite to replace it"):
        DatasetWriter(path, **header()).open()
    assert path.read_bytes() == b"previous"
    assert sorted(item.name for item in tmp_path.iterdir()) == ["out.h5"]
    with DatasetWriter(path, overwrite=True, **header()) as writer:
        writer.write_session(SESSIONS[0], make_frames(0, 2, with_pose=False))
    assert validate(path) == []


def _write_one_frame(tmp_path: Path, frame: Frame) -> None:
    with DatasetWriter(tmp_path / "bad.h5", **header()) as writer:
        writer.write_session(SESSIONS[0], [frame])


def _good_frame() -> Frame:
    return make_frames(0, 1, with_pose=False)[0]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: dataclasses.replace(f, images={"cam0": f.images["cam0"]}), "expected exactly"),
        (
            lambda f: dataclasses.replace(f, images={**f.images, "cam1": f.images["cam1"][:, :4]}),
            "give (6, 8, 3) uint8",
        ),
        (lambda f: dataclasses.replace(f, images={**f.images, "cam1": f.images["cam1"].astype(np.float32)}), "uint8"),
        (lambda f: dataclasses.replace(f, clouds={"kinect9": f.clouds["kinect0"]}), "unknown views"),
        (lambda f: dataclasses.replace(f, clouds={"kinect0": ViewCloud(np.full((3, 3), np.nan))}), "NaN"),
        (lambda f: dataclasses.replace(f, clouds={"kinect0": ViewCloud(np.zeros((3, 2)))}), "shape (3, 2)"),
        (lambda f: dataclasses.replace(f, clouds={"kinect0": ViewCloud(np.zeros((0, 3)))}), "no points"),
        (lambda f: dataclasses.replace(f, time_ns=1.5), "not an integer"),
    ],
)
def test_malformed_frames_are_refused_with_the_frame_uid(tmp_path: Path, change, message: str) -> None:
    with pytest.raises(RecordError) as caught:
        _write_one_frame(tmp_path, change(_good_frame()))
    assert "frame s01/000000" in str(caught.value)
    assert message in str(caught.value)
    assert not (tmp_path / "bad.h5").exists()


def test_timestamps_must_increase_within_a_session(tmp_path: Path) -> None:
    frames = make_frames(0, 3, with_pose=False)
    frames[2] = dataclasses.replace(frames[2], time_ns=frames[1].time_ns)
    refused = pytest.raises(RecordError, match=r"frame s01/000002: time_ns .* does not increase")
    with refused, DatasetWriter(tmp_path / "x.h5", **header()) as writer:
        writer.write_session(SESSIONS[0], frames)


def test_a_non_rigid_camera_pose_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    given = header()
    skewed = rigid()
    skewed[0, 1] += 0.2
    given["cameras"][0] = dataclasses.replace(given["cameras"][0], pose=skewed)
    with pytest.raises(RecordError, match="/cameras/internal/cam0: pose has a rotation that is not orthonormal"):
        DatasetWriter(tmp_path / "x.h5", **given)


def test_session_ids_must_be_unique_and_safe(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "x.h5", **header()) as writer:
        writer.write_session(SESSIONS[0], make_frames(0, 1, with_pose=False))
        with pytest.raises(RecordError, match="already written"):
            writer.session(SESSIONS[0])
        with pytest.raises(RecordError, match="name 'a/b' is not allowed"):
            writer.session(SessionInfo("a/b", "free"))


def test_a_pose_must_be_given_in_every_frame_or_none(tmp_path: Path) -> None:
    frames = make_frames(0, 2, with_pose=True)
    frames[1] = dataclasses.replace(frames[1], pose=None)
    refused = pytest.raises(RecordError, match="frame s01/000001: body pose given in some frames")
    with refused, DatasetWriter(tmp_path / "x.h5", **header()) as writer:
        writer.write_session(SESSIONS[0], frames)


def test_a_dataset_without_frames_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="no session was written"), DatasetWriter(tmp_path / "x.h5", **header()):
        pass
    assert list(tmp_path.iterdir()) == []


def test_fingerprint_depends_on_content_not_on_when_it_was_written(tmp_path: Path) -> None:
    first, second = tmp_path / "a.h5", tmp_path / "b.h5"
    write_dataset(first)
    write_dataset(second)
    with open_dataset(first) as a, open_dataset(second) as b:
        assert a.fingerprint == b.fingerprint
        assert len(a.fingerprint) == 64

    frames = make_frames(0, 2, with_pose=False)
    frames[1].images["cam0"][0, 0, 0] ^= 1
    changed = tmp_path / "c.h5"
    with DatasetWriter(changed, **header()) as writer:
        writer.write_session(SESSIONS[0], frames)
    unchanged = tmp_path / "d.h5"
    with DatasetWriter(unchanged, **header()) as writer:
        writer.write_session(SESSIONS[0], make_frames(0, 2, with_pose=False))
    with open_dataset(changed) as c, open_dataset(unchanged) as d:
        assert c.fingerprint != d.fingerprint


def test_a_refused_frame_leaves_the_session_consistent_for_the_next(tmp_path: Path) -> None:
    frames = make_frames(0, 3, with_pose=True)
    colourless = dataclasses.replace(frames[1], clouds={"kinect0": ViewCloud(frames[1].clouds["kinect0"].points)})
    path = tmp_path / "x.h5"
    with DatasetWriter(path, **header()) as writer, writer.session(SESSIONS[0]) as session:
        session.append(frames[0])
        with pytest.raises(RecordError, match="colors given in some present frames"):
            session.append(colourless)
        session.append(frames[1])
        session.append(frames[2])
    assert validate(path) == []
    with open_dataset(path) as dataset:
        assert len(dataset) == 3
