"""ROS 1 and ROS 2 bags from the rosbags writers, the project's exporter and other projects read back exactly."""

from __future__ import annotations

import shutil
import sqlite3
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.ros import RosbagReader
from softprop_data.errors import ConversionError
from softprop_data.records.messages import (
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
)
from softprop_data.simulate.run import simulate
from softprop_data.simulate.simulator import Simulation, SimulationConfig

FORMATS = ("ros1", "ros1-bz2", "ros1-lz4", "sqlite3", "mcap")
EXTERNAL = Path(__file__).resolve().parents[2].parent / "shared" / "external"
METRES = ReaderOptions(length_unit="m")
START = 1_700_000_000_123_456_789
DELAY = 7_000  # bag time = stamp + DELAY: the recorder saw each message a little after its stamp
HALF = float(np.sqrt(0.5))
RNG = np.random.default_rng(5)
RGB = RNG.integers(0, 256, (3, 4, 3), dtype=np.uint8)
GRAY = RNG.integers(0, 256, (3, 4), dtype=np.uint8)
ALPHA = RNG.integers(0, 256, (3, 4, 1), dtype=np.uint8)
DEPTH_MM = np.array([[0, 1, 65535, 600], [1200, 7, 8, 9], [300, 301, 302, 303]], dtype=np.uint16)
DEPTH_M = np.array([[0.5, np.nan, np.inf, 1.25], [2.0, -np.inf, 0.0, 3.5], [0.001, 1.0, 2.0, 4.0]], np.float32)
JPEG = cv2.imencode(".jpg", RGB)[1].tobytes()
PNG = cv2.imencode(".png", RGB)[1].tobytes()
K = np.array([[525.0, 0.0, 319.5], [0.0, 526.0, 239.5], [0.0, 0.0, 1.0]])
D = np.array([0.1, -0.2, 0.001, 0.002, 0.03])
CLOUD_XYZ = np.array(
    [[0.1, 0.2, 0.3], [np.nan, 1.0, 1.0], [-0.5, 0.25, 1.125], [0.0, 0.0, 0.0], [1.0, np.inf, 2.0], [2.5, -1.5, 0.75]]
)
CLOUD_RGB = RNG.integers(0, 256, (6, 3), dtype=np.uint8)
BIG_XYZ = np.array([[1.5, -2.0, 0.25], [0.5, 0.5, 0.5], [-1.0, 3.0, 2.0]], dtype=np.float32)


# ------------------------------------------------------------------------------------------ bag writing


def ros1_store() -> Any:
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"))
    return store


class Ros:
    """Builds messages of one ROS generation with the real rosbags types."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = ros1_store() if ros1 else get_typestore(Stores.ROS2_HUMBLE)
        self.types = self.store.types

    def serialize(self, message: Any, msgtype: str) -> bytes:
        return bytes(
            self.store.serialize_ros1(message, msgtype) if self.ros1 else self.store.serialize_cdr(message, msgtype)
        )

    def header(self, stamp: int, frame: str = "cam") -> Any:
        time = self.types["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        return self.types["std_msgs/msg/Header"](stamp=time, frame_id=frame, **({"seq": 3} if self.ros1 else {}))

    def image(self, stamp: int, pixels: np.ndarray, encoding: str, *, pad: int = 0, big: bool = False) -> Any:
        height, width = pixels.shape[:2]
        rows = np.ascontiguousarray(pixels, dtype=pixels.dtype.newbyteorder(">" if big else "<"))
        rows = rows.view(np.uint8).reshape(height, -1)
        padded = np.concatenate([rows, np.full((height, pad), 0xAB, np.uint8)], axis=1)
        return self.types["sensor_msgs/msg/Image"](
            header=self.header(stamp),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=int(big),
            step=padded.shape[1],
            data=padded.reshape(-1),
        )

    def compressed(self, stamp: int, fmt: str, data: bytes) -> Any:
        array = np.frombuffer(data, np.uint8)
        return self.types["sensor_msgs/msg/CompressedImage"](header=self.header(stamp), format=fmt, data=array)

    def camera_info(self, stamp: int) -> Any:
        calibration = {"d": D, "k": K.reshape(-1), "r": np.eye(3).reshape(-1), "p": np.hstack([K, np.zeros((3, 1))])}
        if self.ros1:
            calibration = {key.upper(): value for key, value in calibration.items()}
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return self.types["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp),
            height=480,
            width=640,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **{key: np.asarray(value, np.float64).reshape(-1) for key, value in calibration.items()},
        )

    def cloud(
        self,
        stamp: int,
        fields: list[tuple[str, int, int]],
        records: np.ndarray,
        *,
        height: int = 1,
        row_pad: int = 0,
        big: bool = False,
    ) -> Any:
        """``records`` is a structured array laid out as ``fields`` say; rows get ``row_pad`` bytes of padding."""
        width = records.size // height
        rows = records.view(np.uint8).reshape(height, -1)
        padded = np.concatenate([rows, np.full((height, row_pad), 0xCD, np.uint8)], axis=1)
        field = self.types["sensor_msgs/msg/PointField"]
        return self.types["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp, "kinect0"),
            height=height,
            width=width,
            fields=[field(name=name, offset=offset, datatype=datatype, count=1) for name, offset, datatype in fields],
            is_bigendian=big,
            point_step=records.dtype.itemsize,
            row_step=padded.shape[1],
            data=padded.reshape(-1),
            is_dense=False,
        )

    def transform(
        self, stamp: int, parent: str, child: str, translation: Iterable[float], xyzw: Iterable[float]
    ) -> Any:
        x, y, z = translation
        qx, qy, qz, qw = xyzw
        return self.types["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp, parent),
            child_frame_id=child,
            transform=self.types["geometry_msgs/msg/Transform"](
                translation=self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
        )

    def pose(self, stamp: int, frame: str, translation: Iterable[float], xyzw: Iterable[float]) -> Any:
        x, y, z = translation
        qx, qy, qz, qw = xyzw
        pose = self.types["geometry_msgs/msg/Pose"](
            position=self.types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )
        return self.types["geometry_msgs/msg/PoseStamped"](header=self.header(stamp, frame), pose=pose)

    def tf(self, transforms: list[Any]) -> Any:
        return self.types["tf2_msgs/msg/TFMessage"](transforms=transforms)


Entry = tuple[str, str, Any]  # topic, msgtype, message; message i is stamped START + i * 1000


def write_bag(folder: Path, fmt: str, content: Callable[[Ros], list[Entry]]) -> Path:
    """A bag in ``fmt`` (see FORMATS) of ``content``, bag times DELAY after the stamps."""
    ros = Ros(fmt.startswith("ros1"))
    writer: Rosbag1Writer | Rosbag2Writer
    if ros.ros1:
        path = folder / f"{fmt}.bag"
        writer = Rosbag1Writer(path)
        if fmt != "ros1":
            writer.set_compression(Rosbag1Writer.CompressionFormat[fmt.split("-")[1].upper()])
    else:
        path = folder / fmt
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Rosbag2Writer(path, version=8, storage_plugin=plugin)
    connections: dict[str, Any] = {}
    with writer:
        for index, (topic, msgtype, message) in enumerate(content(ros)):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=ros.store)
            writer.write(connections[topic], START + index * 1000 + DELAY, ros.serialize(message, msgtype))
    return path


def stamp(index: int) -> int:
    return START + index * 1000


def organised_cloud(ros: Ros, index: int) -> Any:
    """2x3 points: float64 xyz, float32 intensity, packed rgb, an odd point_step of 31, padded rows, NaN and inf."""
    names, formats = ["x", "y", "z", "i", "rgb"], ["<f8", "<f8", "<f8", "<f4", "<u4"]
    layout = np.dtype({"names": names, "formats": formats, "offsets": [0, 8, 16, 24, 27], "itemsize": 31})
    records = np.zeros(6, layout)
    for axis, name in enumerate("xyz"):
        records[name] = CLOUD_XYZ[:, axis]
    records["i"] = np.arange(6)
    rgb = CLOUD_RGB.astype(np.uint32)
    records["rgb"] = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    fields = [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("intensity", 24, 7), ("rgb", 27, 7)]
    return ros.cloud(stamp(index), fields, records, height=2, row_pad=5)


def big_endian_cloud(ros: Ros, index: int) -> Any:
    """Three big-endian float32 points, fields stored z, x, y with padding between."""
    layout = np.dtype({"names": ["z", "x", "y"], "formats": [">f4"] * 3, "offsets": [0, 6, 12], "itemsize": 18})
    records = np.zeros(3, layout)
    for axis, name in enumerate("xyz"):
        records[name] = BIG_XYZ[:, axis]
    return ros.cloud(stamp(index), [("z", 0, 7), ("x", 6, 7), ("y", 12, 7)], records, big=True)


TOPICS = [
    "/cam/rgb8",
    "/cam/bgr8",
    "/cam/mono8",
    "/cam/rgba8",
    "/cam/bgra8",
    "/depth/mm",
    "/depth/mm_big",
    "/depth/m",
    "/cam/jpeg",
    "/cam/png",
    "/cam/info",
    "/cloud/organised",
    "/cloud/big",
    "/body/pose",
    "/tf",
    "/tf_static",
    "/chatter",
]


def rig_content(ros: Ros) -> list[Entry]:
    image, compressed = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
    cloud, tf = "sensor_msgs/msg/PointCloud2", "tf2_msgs/msg/TFMessage"
    rotate_z = (0.0, 0.0, HALF, HALF)
    return [
        ("/cam/rgb8", image, ros.image(stamp(0), RGB, "rgb8", pad=5)),
        ("/cam/bgr8", image, ros.image(stamp(1), RGB[..., ::-1], "bgr8")),
        ("/cam/mono8", image, ros.image(stamp(2), GRAY, "mono8", pad=3)),
        ("/cam/rgba8", image, ros.image(stamp(3), np.concatenate([RGB, ALPHA], axis=2), "rgba8")),
        ("/cam/bgra8", image, ros.image(stamp(4), np.concatenate([RGB[..., ::-1], ALPHA], axis=2), "bgra8")),
        ("/depth/mm", image, ros.image(stamp(5), DEPTH_MM, "16UC1", pad=2)),
        ("/depth/mm_big", image, ros.image(stamp(6), DEPTH_MM, "16UC1", big=True)),
        ("/depth/m", image, ros.image(stamp(7), DEPTH_M, "32FC1", pad=4)),
        ("/cam/jpeg", compressed, ros.compressed(stamp(8), "jpeg", JPEG)),
        ("/cam/png", compressed, ros.compressed(stamp(9), "rgb8; png compressed bgr8", PNG)),
        ("/cam/info", "sensor_msgs/msg/CameraInfo", ros.camera_info(stamp(10))),
        ("/cloud/organised", cloud, organised_cloud(ros, 11)),
        ("/cloud/big", cloud, big_endian_cloud(ros, 12)),
        ("/body/pose", "geometry_msgs/msg/PoseStamped", ros.pose(stamp(13), "world", (0.1, -0.2, 0.3), rotate_z)),
        (
            "/tf",
            tf,
            ros.tf(
                [
                    ros.transform(stamp(14) + 1, "world", "rig", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)),
                    ros.transform(stamp(14) + 2, "rig", "cam", (0.0, 0.0, -0.02), (HALF, 0.0, 0.0, HALF)),
                ]
            ),
        ),
        ("/tf_static", tf, ros.tf([ros.transform(stamp(15), "world", "kinect0", (0.0, 0.0, -0.6), rotate_z)])),
        ("/chatter", "std_msgs/msg/String", ros.types["std_msgs/msg/String"](data="hello")),
        ("/cam/rgb8", image, ros.image(stamp(17), RGB[::-1], "rgb8", pad=5)),
    ]


@pytest.fixture(scope="module")
def rig_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("rig")
    return {fmt: write_bag(folder, fmt, rig_content) for fmt in FORMATS}


def read_all(path: Path, topics: Iterable[str], options: ReaderOptions = METRES) -> dict[str, list[Message]]:
    by_topic: dict[str, list[Message]] = {}
    with RosbagReader(path, options) as reader:
        for message in reader.messages(list(topics)):
            by_topic.setdefault(message.stream, []).append(message)
    return by_topic


def only(messages: dict[str, list[Message]], topic: str, kind: type[Any]) -> Any:
    [message] = messages[topic]
    assert isinstance(message, kind)
    return message


def rotation_z(translation: tuple[float, float, float]) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    matrix[:3, 3] = translation
    return matrix


# ------------------------------------------------------------------------------------- decoded values


@pytest.mark.parametrize("fmt", FORMATS)
def test_colour_encodings_come_back_as_rgb_exactly_whatever_the_row_padding(
    rig_bags: dict[str, Path], fmt: str
) -> None:
    messages = read_all(rig_bags[fmt], ["/cam/rgb8", "/cam/bgr8", "/cam/mono8", "/cam/rgba8", "/cam/bgra8"])
    first, last = messages["/cam/rgb8"]
    assert isinstance(first, ImageMessage) and isinstance(last, ImageMessage)
    np.testing.assert_array_equal(first.image, RGB)
    np.testing.assert_array_equal(last.image, RGB[::-1])
    for topic in ("/cam/bgr8", "/cam/rgba8", "/cam/bgra8"):
        image = only(messages, topic, ImageMessage).image
        assert isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.flags.c_contiguous
        np.testing.assert_array_equal(image, RGB)
    np.testing.assert_array_equal(only(messages, "/cam/mono8", ImageMessage).image, np.repeat(GRAY[..., None], 3, 2))
    assert (first.frame_id, first.time_ns) == ("cam", stamp(0))


@pytest.mark.parametrize("fmt", FORMATS)
def test_depth_images_keep_millimetres_or_metres_with_no_returns_as_zero(rig_bags: dict[str, Path], fmt: str) -> None:
    messages = read_all(rig_bags[fmt], ["/depth/mm", "/depth/mm_big", "/depth/m"])
    for topic in ("/depth/mm", "/depth/mm_big"):
        depth = only(messages, topic, DepthMessage)
        assert depth.depth.dtype == np.uint16 and depth.depth_scale_mm == 1.0
        np.testing.assert_array_equal(depth.depth, DEPTH_MM)
    metres = only(messages, "/depth/m", DepthMessage)
    assert metres.depth.dtype == np.float32 and metres.depth_scale_mm == 1000.0
    np.testing.assert_array_equal(metres.depth, np.where(np.isfinite(DEPTH_M), DEPTH_M, 0.0))


@pytest.mark.parametrize("fmt", FORMATS)
def test_compressed_images_keep_their_jpeg_or_png_bytes(rig_bags: dict[str, Path], fmt: str) -> None:
    messages = read_all(rig_bags[fmt], ["/cam/jpeg", "/cam/png"])
    assert only(messages, "/cam/jpeg", ImageMessage).image == EncodedImage(JPEG, "jpeg")
    assert only(messages, "/cam/png", ImageMessage).image == EncodedImage(PNG, "png")


@pytest.mark.parametrize("fmt", FORMATS)
def test_camera_info_gives_size_intrinsics_and_distortion(rig_bags: dict[str, Path], fmt: str) -> None:
    message = only(read_all(rig_bags[fmt], ["/cam/info"]), "/cam/info", CameraInfoMessage)
    assert (message.info.width, message.info.height, message.info.distortion_model) == (640, 480, "plumb_bob")
    np.testing.assert_array_equal(message.info.intrinsics, K)
    np.testing.assert_array_equal(message.info.distortion, D)


@pytest.mark.parametrize("fmt", FORMATS)
def test_point_clouds_of_any_layout_come_back_in_mm_without_non_finite_points(
    rig_bags: dict[str, Path], fmt: str
) -> None:
    messages = read_all(rig_bags[fmt], ["/cloud/organised", "/cloud/big"])
    organised = only(messages, "/cloud/organised", CloudMessage)
    keep = np.all(np.isfinite(CLOUD_XYZ), axis=1)
    assert organised.points.dtype == np.float32 and organised.frame_id == "kinect0"
    np.testing.assert_allclose(organised.points, CLOUD_XYZ[keep] * 1000.0, rtol=1e-7)
    np.testing.assert_array_equal(organised.colors, CLOUD_RGB[keep])
    big = only(messages, "/cloud/big", CloudMessage)
    assert big.colors is None
    np.testing.assert_allclose(big.points, BIG_XYZ * 1000.0, rtol=1e-7)


@pytest.mark.parametrize("fmt", FORMATS)
def test_poses_and_transforms_become_4x4_matrices_in_mm(rig_bags: dict[str, Path], fmt: str) -> None:
    messages = read_all(rig_bags[fmt], ["/body/pose", "/tf", "/tf_static"])
    pose = only(messages, "/body/pose", PoseMessage)
    assert (pose.parent_frame, pose.child_frame, pose.time_ns) == ("world", "/body/pose", stamp(13))
    np.testing.assert_allclose(pose.matrix, rotation_z((100.0, -200.0, 300.0)), atol=1e-12)
    world_rig, rig_cam = messages["/tf"]
    assert isinstance(world_rig, PoseMessage) and isinstance(rig_cam, PoseMessage)
    assert [(m.stream, m.parent_frame, m.child_frame, m.time_ns) for m in (world_rig, rig_cam)] == [
        ("/tf", "world", "rig", stamp(14) + 1),
        ("/tf", "rig", "cam", stamp(14) + 2),
    ]
    np.testing.assert_allclose(world_rig.matrix[:3, 3], [1000.0, 2000.0, 3000.0])
    np.testing.assert_allclose(rig_cam.matrix, [[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, -20], [0, 0, 0, 1]], atol=1e-12)
    static = only(messages, "/tf_static", PoseMessage)
    assert (static.parent_frame, static.child_frame) == ("world", "kinect0")
    np.testing.assert_allclose(static.matrix, rotation_z((0.0, 0.0, -600.0)), atol=1e-12)


def test_a_millimetre_bag_keeps_its_lengths(rig_bags: dict[str, Path]) -> None:
    messages = read_all(rig_bags["ros1"], ["/body/pose", "/cloud/big"], ReaderOptions(length_unit="mm"))
    np.testing.assert_allclose(only(messages, "/body/pose", PoseMessage).matrix[:3, 3], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(only(messages, "/cloud/big", CloudMessage).points, BIG_XYZ)


@pytest.mark.parametrize("fmt", FORMATS)
def test_messages_come_in_bag_order_stamped_by_their_headers(rig_bags: dict[str, Path], fmt: str) -> None:
    with RosbagReader(rig_bags[fmt], METRES) as reader:
        messages = list(reader.messages(TOPICS[:-1]))
    tf = ["/tf", "/tf"]
    assert [m.stream for m in messages] == [*TOPICS[:14], *tf, "/tf_static", "/cam/rgb8"]
    stamps = [stamp(index) for index in range(14)] + [stamp(14) + 1, stamp(14) + 2, stamp(15), stamp(17)]
    assert [m.time_ns for m in messages] == stamps


@pytest.mark.parametrize("fmt", FORMATS)
def test_topics_list_every_connection_with_type_count_and_stamp_span(rig_bags: dict[str, Path], fmt: str) -> None:
    with RosbagReader(rig_bags[fmt]) as reader:
        topics = {info.topic: info for info in reader.topics()}
        assert reader.kind == ("rosbag1" if fmt.startswith("ros1") else "rosbag2")
    assert sorted(topics) == sorted(TOPICS)
    rgb = topics["/cam/rgb8"]
    assert (rgb.type, rgb.count, rgb.first_ns, rgb.last_ns) == ("sensor_msgs/msg/Image", 2, stamp(0), stamp(17))
    assert (topics["/tf"].type, topics["/tf"].first_ns) == ("tf2_msgs/msg/TFMessage", stamp(14) + 1)
    chatter = topics["/chatter"]  # no header: the bag time
    assert (chatter.type, chatter.count, chatter.first_ns) == ("std_msgs/msg/String", 1, stamp(16) + DELAY)


def test_a_stamp_left_at_zero_takes_the_bag_time(tmp_path: Path) -> None:
    path = write_bag(tmp_path, "mcap", lambda ros: [("/cam", "sensor_msgs/msg/Image", ros.image(0, RGB, "rgb8"))])
    with RosbagReader(path) as reader:
        [message] = reader.messages(["/cam"])
        assert message.time_ns == START + DELAY == reader.topics()[0].first_ns


def test_ros2_bags_without_type_definitions_decode_with_the_standard_types(tmp_path: Path) -> None:
    path = write_bag(tmp_path, "sqlite3", rig_content)
    with sqlite3.connect(next(path.glob("*.db3"))) as database:  # as ROS 2 Humble writes them: no definitions
        database.execute("DELETE FROM message_definitions WHERE topic_type != 'std_msgs/msg/String'")
    messages = read_all(path, ["/cam/rgb8", "/cam/info", "/tf"])
    image = messages["/cam/rgb8"][0]
    assert isinstance(image, ImageMessage)
    np.testing.assert_array_equal(image.image, RGB)
    assert len(messages["/tf"]) == 2 and len(messages["/cam/info"]) == 1


def test_the_kind_follows_the_path(tmp_path: Path, rig_bags: dict[str, Path]) -> None:
    assert RosbagReader(rig_bags["ros1-lz4"]).kind == "rosbag1"
    assert RosbagReader(rig_bags["mcap"]).kind == "rosbag2"
    with pytest.raises(ConversionError, match=r"missing.bag: does not exist; give the .bag file"):
        RosbagReader(tmp_path / "missing.bag")
    (tmp_path / "notes.txt").write_text("")
    with pytest.raises(ConversionError, match=r"notes.txt: is neither a ROS 1 .bag file nor a ROS 2 bag folder"):
        RosbagReader(tmp_path / "notes.txt")


# ------------------------------------------------------------------------------------ the exporter


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimulationConfig, dict[str, Path]]:
    config = SimulationConfig("balloon", frames=4, sessions=1, image_size=(16, 16), depth_size=(32, 24))
    root = tmp_path_factory.mktemp("simulated")
    return config, {fmt: simulate(config, root / fmt, fmt) for fmt in ("rosbag1", "rosbag2", "mcap")}  # type: ignore[arg-type]


@pytest.mark.parametrize("fmt", ["rosbag1", "rosbag2", "mcap"])
def test_the_exporters_bags_read_back_as_the_simulated_messages(
    simulated: tuple[SimulationConfig, dict[str, Path]], fmt: str
) -> None:
    config, folders = simulated
    mapping = read_mapping(folders[fmt] / "mapping.toml")
    [session] = mapping.sessions
    topic_of = {stream.name: stream.topic for stream in mapping.streams}
    counts: Counter[str] = Counter()
    for name, count in session.message_counts.items():
        counts[topic_of[name]] += count
    options = ReaderOptions(length_unit=mapping.source.length_unit)
    with RosbagReader(folders[fmt] / session.recording, options) as reader:
        assert reader.kind == mapping.source.kind
        assert {info.topic: info.count for info in reader.topics()} == counts
        got = list(reader.messages(list(counts)))
    expected = list(Simulation(config).recording(0).messages())
    assert Counter(message.stream for message in got) == counts
    got_by_topic = {topic: [m for m in got if m.stream == topic] for topic in counts}
    for topic in counts:
        want = [m for m in expected if topic_of[m.stream] == topic]
        assert [m.time_ns for m in got_by_topic[topic]] == [m.time_ns for m in want]
        for mine, theirs in zip(got_by_topic[topic], want, strict=True):
            assert_same_record(mine, theirs)


def assert_same_record(mine: Message, theirs: Message) -> None:
    assert type(mine) is type(theirs)
    if isinstance(mine, ImageMessage) and isinstance(theirs, ImageMessage):
        if isinstance(theirs.image, EncodedImage):
            assert mine.image == theirs.image
        else:
            np.testing.assert_array_equal(mine.image, theirs.image)
    elif isinstance(mine, DepthMessage) and isinstance(theirs, DepthMessage):
        np.testing.assert_array_equal(mine.depth, theirs.depth)
        assert mine.depth.dtype == np.uint16 and mine.depth_scale_mm == 1.0
    elif isinstance(mine, CameraInfoMessage) and isinstance(theirs, CameraInfoMessage):
        np.testing.assert_allclose(mine.info.intrinsics, theirs.info.intrinsics)
        assert (mine.info.width, mine.info.height) == (theirs.info.width, theirs.info.height)
    elif isinstance(mine, PoseMessage) and isinstance(theirs, PoseMessage):
        assert (mine.parent_frame, mine.child_frame) == (theirs.parent_frame, theirs.child_frame)
        np.testing.assert_allclose(mine.matrix, theirs.matrix, atol=1e-9)
    elif isinstance(mine, CloudMessage) and isinstance(theirs, CloudMessage):
        np.testing.assert_allclose(mine.points, theirs.points, atol=1e-3)


# ------------------------------------------------------------------------------- other projects' bags


def external(relative: str) -> Path:
    path = EXTERNAL / relative
    if not path.exists():
        pytest.skip(f"{path} is absent: the shared sample files are not checked out beside the project")
    return path


def raw_messages(path: Path) -> dict[str, Any]:
    """topic -> its first message, deserialised by rosbags itself."""
    first: dict[str, Any] = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            first.setdefault(connection.topic, reader.deserialize(raw, connection.msgtype))
    return first


def test_ros_numpys_bag_gives_its_image_cloud_and_png() -> None:
    path = external("ros_numpy/test.bag")
    with RosbagReader(path, METRES) as reader:
        topics = {info.topic: (info.type, info.count) for info in reader.topics()}
        messages = list(reader.messages(["/image", "/pointcloud", "/compressedimage"]))
        with pytest.raises(ConversionError, match=r"topic /pose carries geometry_msgs/msg/Pose, which softprop-data"):
            list(reader.messages(["/pose"]))
    assert topics["/image"] == ("sensor_msgs/msg/Image", 1)
    assert topics["/pose"] == ("geometry_msgs/msg/Pose", 1)
    assert topics["/transform"] == ("geometry_msgs/msg/Transform", 1)
    image, cloud, png = messages
    raw = raw_messages(path)
    assert isinstance(image, ImageMessage) and isinstance(image.image, np.ndarray)
    assert raw["/image"].encoding == "rgb8" and image.image.shape == (240, 360, 3)
    np.testing.assert_array_equal(image.image.reshape(-1), raw["/image"].data)
    assert isinstance(cloud, CloudMessage) and cloud.points.shape == (100, 3) and cloud.colors is not None
    records = np.frombuffer(raw["/pointcloud"].data, np.uint8).reshape(100, 15)
    np.testing.assert_allclose(cloud.points, records[:, :12].copy().view("<f4") * 1000.0, rtol=1e-6)
    np.testing.assert_array_equal(cloud.colors, records[:, 12:15])
    assert isinstance(png, ImageMessage) and isinstance(png.image, EncodedImage) and png.image.encoding == "png"
    assert cv2.imdecode(np.frombuffer(png.image.data, np.uint8), cv2.IMREAD_UNCHANGED) is not None


TWIN_TOPICS = [
    "/test/sensor_msgs/camera_info",
    "/test/sensor_msgs/point_cloud2",
    "/test/tf2_msgs/tf_message",
    "/test/geometry_msgs/pose_stamped",
    "/test/geometry_msgs/transform_stamped",
]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbags_rs_bags_decode_their_calibration_clouds_and_transforms(storage: str) -> None:
    path = external(f"rosbags_rs/test_bag_{storage}")
    with RosbagReader(path, METRES) as reader:
        topics = {info.topic: (info.type, info.count) for info in reader.topics()}
        messages = read_all(path, TWIN_TOPICS)
    assert len(topics) == 94 and set(count for _, count in topics.values()) == {2}
    assert topics["/test/sensor_msgs/image"] == ("sensor_msgs/msg/Image", 2)
    info = messages["/test/sensor_msgs/camera_info"][0]
    assert isinstance(info, CameraInfoMessage) and (info.info.width, info.info.height) == (640, 480)
    np.testing.assert_array_equal(info.info.intrinsics, [[525, 0, 320], [0, 525, 240], [0, 0, 1]])
    np.testing.assert_array_equal(info.info.distortion, [0.1, -0.2, 0.001, 0.002, 0.0])
    cloud = messages["/test/sensor_msgs/point_cloud2"][0]
    assert isinstance(cloud, CloudMessage) and cloud.points.shape == (3, 3)
    for topic, child in [("/test/tf2_msgs/tf_message", "child_frame"), ("/test/geometry_msgs/pose_stamped", None)]:
        pose = messages[topic][0]
        assert isinstance(pose, PoseMessage) and pose.parent_frame == "test_frame"
        assert pose.child_frame == (child or topic)
        np.testing.assert_allclose(pose.matrix, [[1, 0, 0, 1000], [0, 1, 0, 2000], [0, 0, 1, 3000], [0, 0, 0, 1]])


def test_rosbags_rs_twins_give_the_same_content_from_sqlite3_and_mcap() -> None:
    sqlite, mcap = (
        read_all(external(f"rosbags_rs/test_bag_{storage}"), TWIN_TOPICS) for storage in ("sqlite3", "mcap")
    )
    assert sorted(sqlite) == sorted(mcap) == sorted(TWIN_TOPICS)
    for topic in TWIN_TOPICS:  # the twins were recorded apart, so only their stamps differ
        assert [content(message) for message in sqlite[topic]] == [content(message) for message in mcap[topic]]


def content(message: Message) -> str:
    fields = {key: value for key, value in vars(message).items() if key != "time_ns"}
    return repr(
        {key: value.tolist() if isinstance(value, np.ndarray) else repr(value) for key, value in fields.items()}
    )


def test_rosbags_rs_images_whose_data_is_cut_short_are_refused_or_skipped() -> None:
    path = external("rosbags_rs/test_bag_mcap")
    with RosbagReader(path) as reader, pytest.raises(ConversionError) as raised:
        list(reader.messages(["/test/sensor_msgs/image"]))
    assert str(raised.value).startswith(f"{path}: Image on topic /test/sensor_msgs/image at stamp ")
    assert "holds 30 bytes with step 1920, too few for 640x480 rgb8" in str(raised.value)
    reports: list[BadMessage] = []
    with RosbagReader(path, ReaderOptions(on_error="skip", report=reports.append)) as reader:
        assert list(reader.messages(["/test/sensor_msgs/image", "/test/sensor_msgs/compressed_image"])) == []
    assert sorted(Counter(report.topic for report in reports).items()) == [
        ("/test/sensor_msgs/compressed_image", 2),
        ("/test/sensor_msgs/image", 2),
    ]
    assert all("corrupt JPEG" in r.reason for r in reports if r.topic.endswith("compressed_image"))


def test_the_fiducials_bags_real_jpeg_frame_and_calibration_come_through() -> None:
    path = external("fiducials/aruco_detect_test_aruco_marker.bag")
    topics = ["/raspicam_node/image/compressed", "/raspicam_node/camera_info"]
    messages = read_all(path, topics)
    image = only(messages, topics[0], ImageMessage)
    assert isinstance(image.image, EncodedImage) and image.image.encoding == "jpeg"
    assert cv2.imdecode(np.frombuffer(image.image.data, np.uint8), cv2.IMREAD_COLOR).shape == (720, 1280, 3)
    info = only(messages, topics[1], CameraInfoMessage)
    assert (info.info.width, info.info.height, info.frame_id) == (1280, 720, "raspicam")
    assert info.info.intrinsics[2, 2] == 1.0 and 1000 < info.info.intrinsics[0, 0] < 1500


# ------------------------------------------------------------------------------------------ bad input


def bad_content(ros: Ros) -> list[Entry]:
    image, layout = "sensor_msgs/msg/Image", np.dtype([("intensity", "<f4")])
    return [
        ("/cam/rgb8", image, ros.image(stamp(0), RGB, "rgb8")),
        ("/cam/yuv", image, ros.image(stamp(1), RGB[..., :2], "yuv422")),
        ("/cam/jpeg", "sensor_msgs/msg/CompressedImage", ros.compressed(stamp(2), "jpeg", JPEG[:3] + b"\0" * 40)),
        ("/cloud", "sensor_msgs/msg/PointCloud2", ros.cloud(stamp(3), [("intensity", 0, 7)], np.zeros(4, layout))),
        ("/cam/rgb8", image, ros.image(stamp(4), RGB, "rgb8")),
    ]


BAD = [
    ("/cam/yuv", r"unsupported encoding yuv422 on topic /cam/yuv at stamp {1}; convert to rgb8/bgr8/mono8/16UC1/32FC1"),
    ("/cam/jpeg", r"corrupt JPEG on topic /cam/jpeg at stamp {2}: the image data does not decode"),
    ("/cloud", r"PointCloud2 on topic /cloud at stamp {3} has no xyz fields \(fields: intensity\)"),
]


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
@pytest.mark.parametrize(("topic", "pattern"), BAD)
def test_a_message_that_cannot_be_decoded_names_the_file_topic_and_stamp(
    tmp_path: Path, fmt: str, topic: str, pattern: str
) -> None:
    path = write_bag(tmp_path, fmt, bad_content)
    expected = pattern.format(*(stamp(index) for index in range(5)))
    with RosbagReader(path) as reader, pytest.raises(ConversionError, match=f"^{path}: {expected}"):
        list(reader.messages(["/cam/rgb8", topic]))


@pytest.mark.parametrize("fmt", ["ros1-bz2", "sqlite3"])
def test_under_skip_bad_messages_are_reported_and_the_rest_comes_through(tmp_path: Path, fmt: str) -> None:
    path = write_bag(tmp_path, fmt, bad_content)
    reports: list[BadMessage] = []
    with RosbagReader(path, ReaderOptions(on_error="skip", report=reports.append)) as reader:
        messages = list(reader.messages(["/cam/rgb8", "/cam/yuv", "/cam/jpeg", "/cloud"]))
    assert [(m.stream, m.time_ns) for m in messages] == [("/cam/rgb8", stamp(0)), ("/cam/rgb8", stamp(4))]
    assert [(r.source, r.topic, r.time_ns) for r in reports] == [
        (str(path), "/cam/yuv", stamp(1)),
        (str(path), "/cam/jpeg", stamp(2)),
        (str(path), "/cloud", stamp(3)),
    ]
    assert "unsupported encoding yuv422" in reports[0].reason
    with RosbagReader(path, ReaderOptions(on_error="skip")) as reader:  # nobody to tell: still left out
        assert len(list(reader.messages(["/cam/rgb8", "/cam/yuv"]))) == 2


@pytest.mark.parametrize("fmt", ["ros1", "ros1-lz4", "sqlite3", "mcap"])
def test_a_bag_cut_in_half_is_refused_as_truncated_naming_the_file(tmp_path: Path, fmt: str) -> None:
    path = write_bag(tmp_path, fmt, rig_content)
    data_file = path if path.is_file() else next(file for file in path.iterdir() if file.suffix in (".db3", ".mcap"))
    data_file.write_bytes(data_file.read_bytes()[: data_file.stat().st_size // 2])
    with (
        pytest.raises(ConversionError, match=f"^{path}: the bag is truncated or damaged"),
        RosbagReader(path) as reader,
    ):
        list(reader.messages(["/cam/rgb8"]))


def test_a_damaged_chunk_is_refused_even_under_skip(tmp_path: Path) -> None:
    path = write_bag(tmp_path, "ros1-bz2", rig_content)
    data = bytearray(path.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    damaged = pytest.raises(ConversionError, match=f"^{path}: the bag is truncated or damaged")
    with RosbagReader(path, ReaderOptions(on_error="skip")) as reader, damaged:
        list(reader.messages(TOPICS[:-1]))


def test_asking_for_an_unconvertible_type_or_a_missing_topic_is_refused(rig_bags: dict[str, Path]) -> None:
    path = rig_bags["sqlite3"]
    with RosbagReader(path) as reader:
        with pytest.raises(ConversionError, match=f"^{path}: topic /chatter carries std_msgs/msg/String, which"):
            list(reader.messages(["/cam/rgb8", "/chatter"]))
        with pytest.raises(ConversionError, match=r"topic /cam/nope is not in the bag \(it has /body/pose, "):
            list(reader.messages(["/cam/nope"]))
        assert list(reader.messages([])) == []


def test_a_copied_bag_folder_hashes_the_same(tmp_path: Path, rig_bags: dict[str, Path]) -> None:
    shutil.copytree(rig_bags["mcap"], tmp_path / "copy")
    assert RosbagReader(tmp_path / "copy").sha256() == RosbagReader(rig_bags["mcap"]).sha256()


def test_messages_can_be_read_again_and_left_unfinished(rig_bags: dict[str, Path]) -> None:
    with RosbagReader(rig_bags["ros1-lz4"]) as reader:
        unfinished = reader.messages(["/cam/rgb8"])
        assert next(unfinished).time_ns == stamp(0)
        assert [m.stream for m in reader.messages(["/cam/info", "/cam/rgb8"])] == [
            "/cam/rgb8",
            "/cam/info",
            "/cam/rgb8",
        ]
        assert [m.time_ns for m in unfinished] == [stamp(17)]
