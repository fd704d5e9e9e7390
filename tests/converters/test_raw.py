"""Raw capture folders, and ad-hoc RGB-D folders described by a RawPattern, read back as capture records."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from simulate.export_builders import SHA, by_stream, decode_png, rig, sessions

from softprop_data._open3d import open3d
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.raw import PatternStream, RawCaptureReader, RawPattern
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
from softprop_data.simulate.export import export_recording
from softprop_data.simulate.run import simulate
from softprop_data.simulate.simulator import Simulation, SimulationConfig

PRIMESENSE = Path(__file__).resolve().parents[3] / "shared" / "external" / "open3d_rgbd"  # ../shared from the repo
CONFIG = SimulationConfig("balloon", frames=4, sessions=1, image_size=(16, 16), depth_size=(32, 24))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(CONFIG, tmp_path_factory.mktemp("raw") / "out", "raw") / "s01"


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_recording(tmp_path_factory.mktemp("raw") / "out", "raw", rig(), sessions(), source_sha256=SHA)


@pytest.fixture
def primesense() -> Path:
    if not (PRIMESENSE / "camera_primesense.json").is_file():
        pytest.skip(f"the external Open3D RGB-D sample is absent ({PRIMESENSE}); it comes with the shared test files")
    return PRIMESENSE


def capture(folder: Path, streams: dict[str, tuple[str, list[list[object]]]]) -> Path:
    """A hand-written raw capture: stream -> (kind, index rows after the header)."""
    header = {"depth": ["time_ns", "frame_id", "file", "depth_scale_mm"], "pose": ["time_ns", "parent_frame"]}
    entries = []
    for name, (kind, rows) in streams.items():
        (folder / "streams" / name).mkdir(parents=True)
        with (folder / "streams" / name / "index.csv").open("w", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(header.get(kind, ["time_ns", "frame_id", "file"]))
            writer.writerows(rows)
        entries.append({"name": name, "kind": kind, "frame_id": "cam0", "rate_hz": 30.0, "role": "internal:cam0"})
    description = {"format": "softprop-raw-capture", "version": "1.0.0", "session": "s01", "streams": entries}
    (folder / "capture.json").write_text(json.dumps(description))
    return folder


def same(got: Message, expected: Message) -> bool:
    if type(got) is not type(expected) or (got.stream, got.time_ns) != (expected.stream, expected.time_ns):
        return False
    if isinstance(got, ImageMessage) and isinstance(expected, ImageMessage):
        original = expected.image
        pixels = decode_png(original.data) if isinstance(original, EncodedImage) else original
        return np.array_equal(got.image, pixels)  # type: ignore[arg-type]
    if isinstance(got, DepthMessage) and isinstance(expected, DepthMessage):
        return got.depth.dtype == np.uint16 and np.array_equal(got.depth, expected.depth)
    if isinstance(got, CameraInfoMessage) and isinstance(expected, CameraInfoMessage):
        return np.array_equal(got.info.intrinsics, expected.info.intrinsics) and (
            got.info.width,
            got.info.height,
            got.info.distortion_model,
        ) == (expected.info.width, expected.info.height, expected.info.distortion_model)
    if isinstance(got, PoseMessage) and isinstance(expected, PoseMessage):
        return np.array_equal(got.matrix, expected.matrix) and got.child_frame == expected.child_frame
    if isinstance(got, CloudMessage) and isinstance(expected, CloudMessage):
        return np.array_equal(got.points, expected.points) and np.array_equal(got.colors, expected.colors)
    return False


def test_a_simulated_capture_gives_back_every_message_in_stamp_order_exactly(simulated: Path) -> None:
    expected = list(Simulation(CONFIG).recording(0).messages())
    with RawCaptureReader(simulated) as reader:
        got = list(reader.messages([info.topic for info in reader.topics()]))
    assert [(message.stream, message.time_ns) for message in got] == [(m.stream, m.time_ns) for m in expected]
    assert all(same(message, original) for message, original in zip(got, expected, strict=True))


def test_topics_are_the_capture_json_streams_with_kind_count_and_span(simulated: Path) -> None:
    expected = list(Simulation(CONFIG).recording(0).messages())
    topics = {info.topic: info for info in RawCaptureReader(simulated).topics()}
    assert list(topics) == [
        "cam0/image",
        "cam0/camera_info",
        "kinect0/depth",
        "kinect0/color",
        "kinect0/camera_info",
        "tf/kinect0",
    ]
    depth = [message.time_ns for message in expected if message.stream == "kinect0/depth"]
    assert (topics["kinect0/depth"].type, topics["kinect0/depth"].count) == ("depth", len(depth))
    assert (topics["kinect0/depth"].first_ns, topics["kinect0/depth"].last_ns) == (min(depth), max(depth))


def test_clouds_poses_and_encoded_pngs_come_back_from_the_exporter(exported: Path) -> None:
    expected = by_stream(sessions()[1])
    streams = ["kinect0/points", "body/pose", "cam1/image"]
    got = list(RawCaptureReader(exported / "s02").messages(streams))
    for stream in streams:
        mine = [message for message in got if message.stream == stream]
        assert len(mine) == len(expected[stream])
        assert all(same(message, original) for message, original in zip(mine, expected[stream], strict=True))
    assert [message.time_ns for message in got] == sorted(message.time_ns for message in got)


def test_a_mapped_stream_missing_from_the_capture_is_named_with_the_streams_it_has(simulated: Path) -> None:
    with pytest.raises(ConversionError, match=r"no stream 'cam7/image' in the raw capture; it has cam0/image, "):
        RawCaptureReader(simulated).messages(["cam0/image", "cam7/image"])


def test_a_corrupt_jpeg_fails_naming_the_file_or_is_reported_and_left_out(tmp_path: Path) -> None:
    good = cv2.imencode(".jpg", np.full((4, 6, 3), 200, np.uint8))[1].tobytes()
    folder = capture(tmp_path / "s01", {"cam0/image": ("image", [[10, "cam0", "a.jpg"], [20, "cam0", "b.jpg"]])})
    (folder / "streams/cam0/image/a.jpg").write_bytes(good)
    (folder / "streams/cam0/image/b.jpg").write_bytes(good[: len(good) // 2])
    with pytest.raises(ConversionError, match=r"cam0/image/b\.jpg: not a whole JPEG file .*replace it"):
        list(RawCaptureReader(folder).messages(["cam0/image"]))
    told: list[BadMessage] = []
    [kept] = RawCaptureReader(folder, ReaderOptions(on_error="skip", report=told.append)).messages(["cam0/image"])
    assert isinstance(kept, ImageMessage) and kept.image == EncodedImage(good, "jpeg") and kept.time_ns == 10
    assert [(bad.topic, bad.time_ns, Path(bad.source).name) for bad in told] == [("cam0/image", 20, "b.jpg")]


def test_pcd_clouds_are_read_with_open3d_in_the_recording_unit(tmp_path: Path) -> None:
    folder = capture(tmp_path / "s01", {"kinect0/cloud": ("cloud", [[5, "kinect0", "000000.pcd"]])})
    cloud = open3d().geometry.PointCloud()
    cloud.points = open3d().utility.Vector3dVector(np.array([[0.5, 0.25, -1.0], [0.0, 0.125, 2.0]]))
    open3d().io.write_point_cloud(str(folder / "streams/kinect0/cloud/000000.pcd"), cloud)
    [message] = RawCaptureReader(folder, ReaderOptions(length_unit="m")).messages(["kinect0/cloud"])
    assert isinstance(message, CloudMessage) and message.colors is None
    np.testing.assert_allclose(message.points, [[500.0, 250.0, -1000.0], [0.0, 125.0, 2000.0]])


def test_a_folder_without_capture_json_asks_for_a_pattern(tmp_path: Path) -> None:
    with pytest.raises(ConversionError, match=r"capture\.json.*pass --raw-pattern"):
        RawCaptureReader(tmp_path).topics()


def test_the_primesense_rgbd_folder_reads_as_colour_depth_and_calibration(primesense: Path) -> None:
    reader = RawCaptureReader(primesense, pattern=RawPattern.rgbd())
    assert [(info.topic, info.type, info.count) for info in reader.topics()] == [
        ("camera/camera_info", "camera_info", 1),
        ("camera/color", "color", 5),
        ("camera/depth", "depth", 5),
    ]
    messages = list(reader.messages(["camera/camera_info", "camera/color", "camera/depth"]))
    [info] = [message for message in messages if isinstance(message, CameraInfoMessage)]
    assert (info.info.width, info.info.height) == (640, 480)
    np.testing.assert_array_equal(info.info.intrinsics, [[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])
    colors = [message for message in messages if isinstance(message, ImageMessage)]
    depths = [message for message in messages if isinstance(message, DepthMessage)]
    assert [message.time_ns for message in colors] == [round(index * 1e9 / 30) for index in range(5)]
    for number, (color, depth) in enumerate(zip(colors, depths, strict=True)):
        assert isinstance(color.image, EncodedImage) and color.image.encoding == "jpeg"
        assert color.image.data == (primesense / f"color/{number:05d}.jpg").read_bytes()
        assert cv2.imdecode(np.frombuffer(color.image.data, np.uint8), cv2.IMREAD_COLOR).shape == (480, 640, 3)
        assert depth.depth.shape == (480, 640) and depth.depth.dtype == np.uint16 and depth.depth_scale_mm == 1.0
        expected = cv2.imread(str(primesense / f"depth/{number:05d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(depth.depth, expected)


def test_a_match_file_without_times_gives_the_files_of_one_line_one_stamp(primesense: Path) -> None:
    pattern = RawPattern.rgbd(time="file", timestamps="rgbd.match", rate_hz=10.0)
    topics = RawCaptureReader(primesense, pattern=pattern).topics()
    assert [(info.first_ns, info.last_ns) for info in topics[1:]] == [(0, 400_000_000), (0, 400_000_000)]


def test_stamps_come_from_tum_timestamp_files_file_names_or_numeric_order(tmp_path: Path) -> None:
    pixels = np.zeros((2, 3, 3), np.uint8)
    pixels[0, 0] = (255, 0, 0)  # red, to check RGB order
    for folder, names in {"rgb": ["1305031102.175304", "1305031102.211214"], "seq": ["frame9", "frame10"]}.items():
        (tmp_path / folder).mkdir()
        for name in names:
            cv2.imwrite(str(tmp_path / folder / f"{name}.png"), cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR))
    (tmp_path / "rgb.txt").write_text(
        "# color images\n# timestamp filename\n1305031102.175304 rgb/1305031102.175304.png\n"
        "1305031102.211214 rgb/1305031102.211214.png\n"
    )
    pattern = RawPattern(
        (
            PatternStream("tum/listed", "image", "rgb/*.png", time="file", timestamps="rgb.txt"),
            PatternStream("tum/named", "image", "rgb/*.png", time="name"),
            PatternStream("seq/image", "image", "seq/*.png", rate_hz=2.0),
        )
    )
    messages = list(RawCaptureReader(tmp_path, pattern=pattern).messages(["tum/listed", "tum/named", "seq/image"]))
    stamps = {stream: [m.time_ns for m in messages if m.stream == stream] for stream in ("tum/listed", "tum/named")}
    assert stamps["tum/listed"] == stamps["tum/named"] == [1_305_031_102_175_304_000, 1_305_031_102_211_214_000]
    sequence = [message for message in messages if message.stream == "seq/image"]
    assert [message.time_ns for message in sequence] == [0, 500_000_000]
    assert isinstance(sequence[0].image, np.ndarray) and tuple(sequence[0].image[0, 0]) == (255, 0, 0)


def test_a_pattern_that_matches_no_file_is_named(tmp_path: Path) -> None:
    (tmp_path / "color").mkdir()
    cv2.imwrite(str(tmp_path / "color" / "00000.jpg"), np.zeros((4, 4, 3), np.uint8))
    pattern = RawPattern.rgbd(depth="depth/*.png", intrinsics=None)
    with pytest.raises(ConversionError, match=r"no file matches 'depth/\*\.png' \(stream 'camera/depth'\)"):
        RawCaptureReader(tmp_path, pattern=pattern).topics()
