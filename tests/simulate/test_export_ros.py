"""ROS exports read back with the real rosbags readers give back every message, stamp and value."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag1 import Reader as Rosbag1Reader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_typestore
from simulate.export_builders import SHA, by_stream, decode_png, matrix_from, rig, sessions

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.records.messages import EncodedImage
from softprop_data.simulate.export import export_recording

FORMATS = ("rosbag1", "rosbag2", "mcap")
TOPICS = {
    "cam0/image": ("/cam0/image", "sensor_msgs/msg/Image"),
    "cam0/camera_info": ("/cam0/camera_info", "sensor_msgs/msg/CameraInfo"),
    "cam1/image": ("/cam1/image/compressed", "sensor_msgs/msg/CompressedImage"),
    "cam1/camera_info": ("/cam1/camera_info", "sensor_msgs/msg/CameraInfo"),
    "kinect0/depth": ("/kinect0/depth", "sensor_msgs/msg/Image"),
    "kinect0/color": ("/kinect0/color", "sensor_msgs/msg/Image"),
    "kinect0/camera_info": ("/kinect0/camera_info", "sensor_msgs/msg/CameraInfo"),
    "kinect0/points": ("/kinect0/points", "sensor_msgs/msg/PointCloud2"),
    "tf/kinect0": ("/tf_static", "tf2_msgs/msg/TFMessage"),
    "body/pose": ("/body/pose", "geometry_msgs/msg/PoseStamped"),
}


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("ros")
    return {fmt: export_recording(root / fmt, fmt, rig(), sessions(), source_sha256=SHA) for fmt in FORMATS}  # type: ignore[arg-type]


def read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(bag time, message)], through AnyReader as a user would."""
    topics: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, timestamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return topics


def stamp(message: Any) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def field(message: Any, ros1_name: str) -> Any:
    """A CameraInfo matrix: ROS 1 spells it K, D, P; ROS 2 k, d, p."""
    return getattr(message, ros1_name) if hasattr(message, ros1_name) else getattr(message, ros1_name.lower())


@pytest.mark.parametrize("fmt", FORMATS)
def test_each_session_becomes_one_bag_with_a_mapping_beside_it(exports: dict[str, Path], fmt: str) -> None:
    folder = exports[fmt]
    bags = ["s01.bag", "s02.bag"] if fmt == "rosbag1" else ["s01", "s02"]
    assert sorted(path.name for path in folder.iterdir()) == sorted(
        [*bags, "mapping.toml", "body_prototype.ply", "body_rest.ply"]
    )
    mapping = read_mapping(folder / "mapping.toml")
    assert [session.recording for session in mapping.sessions] == bags
    assert mapping.source.length_unit == "m"
    assert (mapping.source.kind, mapping.source.storage) == {
        "rosbag1": ("rosbag1", None),
        "rosbag2": ("rosbag2", "sqlite3"),
        "mcap": ("rosbag2", "mcap"),
    }[fmt]


@pytest.mark.parametrize("fmt", FORMATS)
def test_topics_types_counts_and_stamps_come_back_exactly(exports: dict[str, Path], fmt: str) -> None:
    for session in sessions():
        path = exports[fmt] / (f"{session.info.id}.bag" if fmt == "rosbag1" else session.info.id)
        topics = read_bag(path)
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            types = {connection.topic: connection.msgtype for connection in reader.connections}
        expected = by_stream(session)
        assert set(topics) == {topic for topic, _ in TOPICS.values()}
        for stream, messages in expected.items():
            topic, msgtype = TOPICS[stream]
            assert types[topic] == msgtype
            got = topics[topic]
            assert len(got) == len(messages)
            for (bag_time, message), original in zip(got, messages, strict=True):
                assert bag_time == original.time_ns
                ros_stamp = stamp(message.transforms[0]) if topic == "/tf_static" else stamp(message)
                assert ros_stamp == original.time_ns


@pytest.mark.parametrize("fmt", FORMATS)
def test_pixels_depth_and_calibration_come_back_exactly(exports: dict[str, Path], fmt: str) -> None:
    session = sessions()[0]
    path = exports[fmt] / ("s01.bag" if fmt == "rosbag1" else "s01")
    topics = read_bag(path)
    expected = by_stream(session)
    for original, (_, message) in zip(expected["cam0/image"], topics["/cam0/image"], strict=True):
        assert (message.encoding, message.height, message.width, message.step) == ("rgb8", 6, 8, 24)
        assert message.header.frame_id == "cam0"
        np.testing.assert_array_equal(message.data.reshape(6, 8, 3), original.image)
    for original, (_, message) in zip(expected["cam1/image"], topics["/cam1/image/compressed"], strict=True):
        assert isinstance(original.image, EncodedImage)
        assert message.format == "png"
        assert message.data.tobytes() == original.image.data
    for original, (_, message) in zip(expected["kinect0/depth"], topics["/kinect0/depth"], strict=True):
        assert (message.encoding, message.is_bigendian, message.step) == ("16UC1", 0, 20)
        np.testing.assert_array_equal(message.data.view("<u2").reshape(7, 10), original.depth)
    for original, (_, message) in zip(expected["kinect0/color"], topics["/kinect0/color"], strict=True):
        np.testing.assert_array_equal(message.data.reshape(7, 10, 3), original.image)
    [original_info] = expected["cam1/camera_info"]
    [(_, info)] = topics["/cam1/camera_info"]
    assert (info.width, info.height, info.distortion_model) == (8, 6, "plumb_bob")
    np.testing.assert_array_equal(field(info, "K").reshape(3, 3), original_info.info.intrinsics)
    np.testing.assert_array_equal(field(info, "D"), original_info.info.distortion)
    np.testing.assert_array_equal(field(info, "P").reshape(3, 4)[:, :3], original_info.info.intrinsics)


@pytest.mark.parametrize("fmt", FORMATS)
def test_transforms_are_in_metres_and_give_back_the_matrices(exports: dict[str, Path], fmt: str) -> None:
    path = exports[fmt] / ("s01.bag" if fmt == "rosbag1" else "s01")
    topics = read_bag(path)
    expected = by_stream(sessions()[0])
    [(_, tf_message)] = topics["/tf_static"]
    [transform] = tf_message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("world", "kinect0")
    t, q = transform.transform.translation, transform.transform.rotation
    matrix = matrix_from((t.x * 1000, t.y * 1000, t.z * 1000), (q.x, q.y, q.z, q.w))
    np.testing.assert_allclose(matrix, expected["tf/kinect0"][0].matrix, atol=1e-9)
    assert abs(t.z - 1.234) < 1e-12  # 1234 mm
    for original, (_, message) in zip(expected["body/pose"], topics["/body/pose"], strict=True):
        p, q = message.pose.position, message.pose.orientation
        assert message.header.frame_id == "world"
        np.testing.assert_allclose(
            matrix_from((p.x * 1000, p.y * 1000, p.z * 1000), (q.x, q.y, q.z, q.w)), original.matrix, atol=1e-9
        )


@pytest.mark.parametrize("fmt", FORMATS)
def test_clouds_are_pointcloud2_in_metres_with_packed_colours(exports: dict[str, Path], fmt: str) -> None:
    path = exports[fmt] / ("s01.bag" if fmt == "rosbag1" else "s01")
    topics = read_bag(path)
    for original, (_, message) in zip(
        by_stream(sessions()[0])["kinect0/points"], topics["/kinect0/points"], strict=True
    ):
        assert [item.name for item in message.fields] == ["x", "y", "z", "rgb"]
        record = message.data.view(np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")]))
        xyz = np.stack([record["x"], record["y"], record["z"]], axis=1) * 1000
        np.testing.assert_allclose(xyz, original.points, rtol=1e-6)
        rgb = np.stack([(record["rgb"] >> shift) & 255 for shift in (16, 8, 0)], axis=1)
        np.testing.assert_array_equal(rgb, original.colors)


def test_ros1_bags_latch_tf_static_with_the_real_tf2_msgs_definition(exports: dict[str, Path]) -> None:
    with Rosbag1Reader(exports["rosbag1"] / "s01.bag") as reader:
        [connection] = [connection for connection in reader.connections if connection.topic == "/tf_static"]
        assert connection.digest == "94810edda583a504dfda3829e70d7eec"  # md5sum of ROS 1 tf2_msgs/TFMessage
        assert connection.ext.latching == 1
        headers = [connection for connection in reader.connections if connection.topic == "/cam0/image"]
        assert headers[0].digest == "060021388200f6f0f447d0fcd9c64743"  # ROS 1 sensor_msgs/Image


@pytest.mark.parametrize(("fmt", "storage"), [("rosbag2", "sqlite3"), ("mcap", "mcap")])
def test_ros2_bags_use_the_requested_storage_and_keep_tf_static_transient_local(
    exports: dict[str, Path], fmt: str, storage: str
) -> None:
    assert f"storage_identifier: {storage}" in (exports[fmt] / "s02" / "metadata.yaml").read_text()
    with Rosbag2Reader(exports[fmt] / "s02") as reader:
        recorded = sum(connection.msgcount for connection in reader.connections)
        assert recorded == sum(len(messages) for messages in by_stream(sessions()[1]).values())
        [connection] = [connection for connection in reader.connections if connection.topic == "/tf_static"]
        assert connection.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
    assert list((exports[fmt] / "s02").glob(f"*.{'db3' if storage == 'sqlite3' else 'mcap'}"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_decoded_compressed_images_are_the_recorded_pixels(exports: dict[str, Path], fmt: str) -> None:
    path = exports[fmt] / ("s01.bag" if fmt == "rosbag1" else "s01")
    [(_, first), *_] = read_bag(path)["/cam1/image/compressed"]
    original = by_stream(sessions()[0])["cam1/image"][0].image
    assert isinstance(original, EncodedImage)
    np.testing.assert_array_equal(decode_png(first.data.tobytes()), decode_png(original.data))
