"""Legacy DeepSoRo folders (in/{i}.npy, ex/{i}_downsample.pcd, ex/pose_{i}.npy) read back as capture records."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softprop_data._open3d import open3d
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.deepsoro import DeepSoRoReader, default_mapping
from softprop_data.errors import ConversionError
from softprop_data.records.messages import CameraInfo, CameraInfoMessage, CloudMessage, ImageMessage, PoseMessage

FRAMES = 12  # 0..11, so that string order (10, 11 before 2) would show
HEIGHT, WIDTH = 4, 6
STREAMS = [*(f"cam{number}/image" for number in range(5)), "kinect0/cloud", "kinect0/pose"]


def stack(index: int) -> np.ndarray:
    """(H, W, 15) uint8: camera c's pixels are (index, c, channel)."""
    pixels = np.zeros((HEIGHT, WIDTH, 15), np.uint8)
    for camera in range(5):
        pixels[..., 3 * camera : 3 * camera + 3] = (index, camera, 7)
    return pixels


def points_m(index: int) -> np.ndarray:
    return np.array([[0.001 * index, 0.5, 1.0], [0.25, -0.125, 0.75]])


def pose_m(index: int) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = (0.01 * index, -0.02, 0.5)
    return matrix


@pytest.fixture
def legacy(tmp_path: Path) -> Path:
    folder = tmp_path / "baymax"
    (folder / "in").mkdir(parents=True)
    (folder / "ex").mkdir()
    o3d = open3d()
    for index in range(FRAMES):
        np.save(folder / "in" / f"{index}.npy", stack(index))
        cloud = o3d.geometry.PointCloud()
        cloud.points = o3d.utility.Vector3dVector(points_m(index))
        o3d.io.write_point_cloud(str(folder / "ex" / f"{index}_downsample.pcd"), cloud)
        np.save(folder / "ex" / f"pose_{index}.npy", pose_m(index))
    return folder


def test_frames_come_in_numeric_order_one_image_per_camera_then_cloud_and_pose(legacy: Path) -> None:
    messages = list(DeepSoRoReader(legacy).messages(STREAMS))
    assert len(messages) == FRAMES * 7
    assert [message.stream for message in messages[:7]] == STREAMS
    images = [message for message in messages if isinstance(message, ImageMessage)]
    assert [int(message.image[0, 0, 0]) for message in images[::5]] == list(range(FRAMES))  # type: ignore[index]
    assert [message.time_ns for message in images[::5]] == [round(index * 1e9 / 30) for index in range(FRAMES)]
    tenth = images[10 * 5 + 3]
    assert (tenth.stream, tenth.frame_id, tenth.image.shape) == ("cam3/image", "cam3", (HEIGHT, WIDTH, 3))  # type: ignore[union-attr]
    np.testing.assert_array_equal(tenth.image, np.broadcast_to(np.array([10, 3, 7], np.uint8), (HEIGHT, WIDTH, 3)))


def test_clouds_and_poses_become_millimetres_at_the_frame_period(legacy: Path) -> None:
    reader = DeepSoRoReader(legacy, period_s=0.1)
    messages = list(reader.messages(["kinect0/cloud", "kinect0/pose"]))
    clouds = [message for message in messages if isinstance(message, CloudMessage)]
    poses = [message for message in messages if isinstance(message, PoseMessage)]
    assert [message.time_ns for message in clouds] == [100_000_000 * index for index in range(FRAMES)]
    np.testing.assert_allclose(clouds[11].points, points_m(11) * 1000.0, rtol=1e-6)
    assert (poses[11].parent_frame, poses[11].child_frame, clouds[11].frame_id) == ("kinect0", "body", "kinect0")
    np.testing.assert_allclose(poses[11].matrix[:3, 3], [110.0, -20.0, 500.0])


def test_channel_first_float_stacks_are_read_as_rgb_images(legacy: Path) -> None:
    np.save(legacy / "in" / "2.npy", np.moveaxis(stack(2), -1, 0).astype(np.float32) / 255.0)
    messages = [m for m in DeepSoRoReader(legacy).messages(["cam1/image"]) if m.time_ns == round(2e9 / 30)]
    assert isinstance(messages[0], ImageMessage) and messages[0].image.dtype == np.uint8  # type: ignore[union-attr]
    assert tuple(messages[0].image[0, 0]) == (2, 1, 7)  # type: ignore[index]


def test_intrinsics_given_are_camera_info_at_the_start(legacy: Path) -> None:
    info = CameraInfo(WIDTH, HEIGHT, np.array([[5.0, 0, 3], [0, 5.0, 2], [0, 0, 1]]))
    reader = DeepSoRoReader(legacy, intrinsics={"cam0": info, "kinect0": info})
    first = next(reader.messages(["cam0/image", "kinect0/camera_info", "cam0/camera_info"]))
    assert isinstance(first, CameraInfoMessage) and (first.stream, first.time_ns) == ("cam0/camera_info", 0)
    assert {topic.topic for topic in reader.topics()} >= {"cam0/camera_info", "kinect0/camera_info"}
    with pytest.raises(ConversionError, match=r"intrinsics for cam9.*name them cam0"):
        DeepSoRoReader(legacy, intrinsics={"cam9": info})


def test_missing_frames_are_listed_or_left_out_and_reported_under_skip(legacy: Path) -> None:
    (legacy / "in" / "5.npy").unlink()
    (legacy / "ex" / "pose_7.npy").unlink()
    with pytest.raises(ConversionError, match=r"2 of frames 0\.\.11 lack files, first 5 \(no in/5\.npy\); 7 \(no "):
        DeepSoRoReader(legacy).messages(STREAMS)
    told: list[BadMessage] = []
    reader = DeepSoRoReader(legacy, ReaderOptions(on_error="skip", report=told.append))
    stamps = sorted({message.time_ns for message in reader.messages(STREAMS)})
    assert stamps == [round(index * 1e9 / 30) for index in range(FRAMES) if index not in (5, 7)]
    assert ["ex/pose_7.npy" in bad.reason for bad in told] == [False, True]


def test_an_in_file_without_its_ex_partner_is_a_missing_frame(legacy: Path) -> None:
    np.save(legacy / "in" / f"{FRAMES}.npy", stack(FRAMES))
    with pytest.raises(ConversionError, match=rf"first {FRAMES} \(no ex/{FRAMES}_downsample\.pcd, ex/pose_{FRAMES}"):
        DeepSoRoReader(legacy).topics()


def test_a_mapped_stream_missing_from_the_folder_is_named_with_the_streams_it_has(legacy: Path) -> None:
    with pytest.raises(ConversionError, match=r"no stream 'cam0/camera_info'.*it has cam0/image, .*kinect0/pose"):
        DeepSoRoReader(legacy).messages(["cam0/image", "cam0/camera_info"])


def test_the_default_mapping_names_what_the_reader_yields_with_identity_calibration(legacy: Path) -> None:
    mapping = default_mapping(legacy)
    assert [camera.image for camera in mapping.cameras] == [f"cam{number}/image" for number in range(5)]
    assert all(np.array_equal(camera.T_body_camera, np.eye(4)) for camera in mapping.cameras)
    [view] = mapping.views
    assert (view.name, view.depth, view.cloud, view.camera_info) == (
        "kinect0",
        "",
        "kinect0/cloud",
        "kinect0/camera_info",
    )
    assert (mapping.source.kind, mapping.source.length_unit, mapping.body.pose.topic) == (
        "deepsoro",
        "m",
        "kinect0/pose",
    )
    assert mapping.sync.reference == "cam0/image" and mapping.sync.tolerance_ms == pytest.approx(500.0 / 30)
    info = CameraInfo(WIDTH, HEIGHT, np.eye(3))
    intrinsics = {name: info for name in [*(camera.name for camera in mapping.cameras), view.name]}
    topics = {topic.topic for topic in DeepSoRoReader(legacy, intrinsics=intrinsics).topics()}
    assert {stream.topic for stream in mapping.streams} == topics
