"""LCM logs written by lcm.EventLog, the project's exporter and lcm-logger read back as capture records."""

from __future__ import annotations

import sys
from pathlib import Path

import lcm
import numpy as np
import pytest
from simulate.export_builders import SHA, by_stream, decode_png, rig, sessions

from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.lcm import LcmLogReader, find_lcm_gen
from softprop_data.errors import ConversionError
from softprop_data.lcmtypes.softprop import cloud_t, depth_t, image_t, pose_t
from softprop_data.records.messages import (
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
)
from softprop_data.simulate.export import export_recording, lcm_channel
from softprop_data.simulate.run import simulate
from softprop_data.simulate.simulator import Simulation, SimulationConfig

EXTERNAL = Path(__file__).resolve().parents[3] / "shared" / "external" / "lcm"  # ../shared from the repository
CONFIG = SimulationConfig("balloon", frames=4, sessions=1, image_size=(16, 16), depth_size=(32, 24))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(CONFIG, tmp_path_factory.mktemp("lcm") / "out", "lcm") / "s01.lcmlog"


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_recording(tmp_path_factory.mktemp("lcm") / "out", "lcm", rig(), sessions(), source_sha256=SHA)


@pytest.fixture
def pronto() -> tuple[Path, Path]:
    log, types = EXTERNAL / "example.lcmlog", EXTERNAL / "types"
    if not log.is_file() or not types.is_dir():
        pytest.skip(f"the external LCM sample is absent ({EXTERNAL}); it comes with the shared test files")
    return log, types


def write_log(path: Path, events: list[tuple[str, object]]) -> Path:
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for channel, message in events:
        log.write_event(message.utime, channel, message.encode())  # type: ignore[attr-defined]
    log.close()
    return path


def pose(time_ns: int, translation_m: tuple[float, float, float]) -> pose_t:
    message = pose_t()
    message.utime, message.timestamp_ns = time_ns // 1000, time_ns
    message.parent_frame, message.child_frame = "world", "body"
    matrix = np.eye(4)
    matrix[:3, 3] = translation_m
    message.matrix = matrix.tolist()
    return message


def image(time_ns: int, width: int, height: int, data: bytes) -> image_t:
    message = image_t()
    message.utime, message.timestamp_ns, message.frame_id = time_ns // 1000, time_ns, "cam0"
    message.width, message.height, message.encoding, message.data, message.size = width, height, "rgb8", data, len(data)
    return message


def assert_same(got: Message, expected: Message, channel: str) -> None:
    assert (type(got), got.stream, got.time_ns) == (type(expected), channel, expected.time_ns)
    if isinstance(got, ImageMessage) and isinstance(expected, ImageMessage):
        if isinstance(expected.image, EncodedImage):
            assert got.image == expected.image
        else:
            np.testing.assert_array_equal(got.image, expected.image)
    elif isinstance(got, DepthMessage) and isinstance(expected, DepthMessage):
        assert got.depth.dtype == np.uint16 and got.depth_scale_mm == expected.depth_scale_mm
        np.testing.assert_array_equal(got.depth, expected.depth)
    elif isinstance(got, CameraInfoMessage) and isinstance(expected, CameraInfoMessage):
        assert (got.info.width, got.info.height, got.info.distortion_model) == (
            expected.info.width,
            expected.info.height,
            expected.info.distortion_model,
        )
        np.testing.assert_array_equal(got.info.intrinsics, expected.info.intrinsics)
        np.testing.assert_array_equal(got.info.distortion, expected.info.distortion)
    elif isinstance(got, PoseMessage) and isinstance(expected, PoseMessage):
        assert (got.parent_frame, got.child_frame) == (expected.parent_frame, expected.child_frame)
        np.testing.assert_array_equal(got.matrix, expected.matrix)
    elif isinstance(got, CloudMessage) and isinstance(expected, CloudMessage):
        np.testing.assert_array_equal(got.points, expected.points)
        np.testing.assert_array_equal(got.colors, expected.colors)


def test_a_simulated_log_gives_back_every_message_in_order_with_exact_stamps_and_pixels(simulated: Path) -> None:
    expected = list(Simulation(CONFIG).recording(0).messages())
    with LcmLogReader(simulated) as reader:
        got = list(reader.messages([info.topic for info in reader.topics()]))
    assert len(got) == len(expected)
    for message, original in zip(got, expected, strict=True):
        assert_same(message, original, lcm_channel(original.stream))


def test_topics_give_each_channel_its_softprop_type_count_and_stamp_span(simulated: Path) -> None:
    expected = list(Simulation(CONFIG).recording(0).messages())
    topics = {info.topic: info for info in LcmLogReader(simulated).topics()}
    assert topics["CAM0_IMAGE"].type == "softprop.image_t"
    assert (topics["KINECT0_DEPTH"].type, topics["TF_KINECT0"].type) == ("softprop.depth_t", "softprop.pose_t")
    images = [message.time_ns for message in expected if message.stream == "cam0/image"]
    assert (topics["CAM0_IMAGE"].count, topics["CAM0_IMAGE"].first_ns, topics["CAM0_IMAGE"].last_ns) == (
        len(images),
        min(images),
        max(images),
    )


def test_clouds_encoded_images_and_tracked_poses_come_back_from_the_exporter(exported: Path) -> None:
    expected = by_stream(sessions()[0])
    with LcmLogReader(exported / "s01.lcmlog") as reader:
        got = list(reader.messages(["KINECT0_POINTS", "CAM1_IMAGE", "BODY_POSE"]))
    for stream in ("kinect0/points", "cam1/image", "body/pose"):
        mine = [message for message in got if message.stream == lcm_channel(stream)]
        for message, original in zip(mine, expected[stream], strict=True):
            assert_same(message, original, lcm_channel(stream))
    first = next(message for message in got if isinstance(message, ImageMessage))
    assert isinstance(first.image, EncodedImage) and decode_png(first.image.data).shape == (6, 8, 3)


def test_events_are_typed_by_fingerprint_and_metres_become_millimetres(tmp_path: Path) -> None:
    cloud = cloud_t()
    cloud.utime, cloud.timestamp_ns, cloud.frame_id = 5, 5_123, "kinect0"
    cloud.xyz, cloud.num_points, cloud.num_coordinates = [0.5, -0.25, 1.0], 1, 3
    path = write_log(tmp_path / "m.lcmlog", [("ANY_NAME", pose(1_000_001, (0.1, 0.2, 0.3))), ("POINTS", cloud)])
    reader = LcmLogReader(path, ReaderOptions(length_unit="m"))
    assert [(info.topic, info.type) for info in reader.topics()] == [
        ("ANY_NAME", "softprop.pose_t"),
        ("POINTS", "softprop.cloud_t"),
    ]
    tracked, points = reader.messages(["ANY_NAME", "POINTS"])
    assert isinstance(tracked, PoseMessage) and tracked.time_ns == 1_000_001
    np.testing.assert_allclose(tracked.matrix[:3, 3], [100.0, 200.0, 300.0])
    assert isinstance(points, CloudMessage) and points.time_ns == 5_123
    np.testing.assert_allclose(points.points, [[500.0, -250.0, 1000.0]])


def test_a_mapped_channel_missing_from_the_log_is_named_with_the_channels_it_has(simulated: Path) -> None:
    with pytest.raises(ConversionError, match=r"no channel 'CAM9_IMAGE'.*it has .*CAM0_IMAGE.*KINECT0_DEPTH"):
        LcmLogReader(simulated).messages(["CAM0_IMAGE", "CAM9_IMAGE"])


def test_a_truncated_log_fails_naming_the_file_or_keeps_what_was_read_under_skip(tmp_path: Path) -> None:
    events = [("POSE", pose(1000 * index, (0.0, 0.0, float(index)))) for index in range(4)]
    path = write_log(tmp_path / "cut.lcmlog", events)
    path.write_bytes(path.read_bytes()[:-40])
    with pytest.raises(ConversionError, match=r"cut\.lcmlog: the LCM log is truncated or damaged .*record it again"):
        list(LcmLogReader(path).messages(["POSE"]))
    told: list[BadMessage] = []
    reader = LcmLogReader(path, ReaderOptions(on_error="skip", report=told.append))
    assert [message.time_ns for message in reader.messages(["POSE"])] == [0, 1000, 2000]
    assert len(told) == 1 and told[0].source == str(path) and "truncated" in told[0].reason


def test_an_event_whose_data_does_not_fit_its_size_fails_naming_channel_and_event(tmp_path: Path) -> None:
    path = write_log(
        tmp_path / "bad.lcmlog", [("CAM0", image(0, 2, 2, bytes(12))), ("CAM0", image(9, 4, 4, bytes(10)))]
    )
    with pytest.raises(ConversionError, match=r"bad\.lcmlog: event 1 on channel 'CAM0': the rgb8 image has 10 bytes"):
        list(LcmLogReader(path).messages(["CAM0"]))
    told: list[BadMessage] = []
    kept = list(LcmLogReader(path, ReaderOptions(on_error="skip", report=told.append)).messages(["CAM0"]))
    assert [message.time_ns for message in kept] == [0] and [bad.time_ns for bad in told] == [9]


def test_a_real_lcm_logger_log_of_a_user_type_lists_and_decodes_every_event(pronto: tuple[Path, Path]) -> None:
    log, types = pronto
    reader = LcmLogReader(log, type_paths=[types])
    [topic] = reader.topics()
    assert (topic.topic, topic.type, topic.count) == ("JOINT_TEST", "pronto.joint_state_t", 10)
    assert topic.first_ns is not None and topic.last_ns is not None and topic.first_ns < topic.last_ns
    events = list(reader.decode_all())
    assert len(events) == 10 and {event.type for event in events} == {"pronto.joint_state_t"}
    assert all(event.message.num_joints == len(event.message.joint_name) == 12 for event in events)
    assert events[0].message.joint_name[0] == "lf_haa_joint"
    assert "pronto" not in sys.modules  # the generated modules leave no trace


def test_without_its_definition_a_user_type_is_listed_by_fingerprint_and_not_converted(
    pronto: tuple[Path, Path],
) -> None:
    reader = LcmLogReader(pronto[0])
    [topic] = reader.topics()
    assert topic.type.startswith("unknown (fingerprint 0x") and topic.count == 10
    with pytest.raises(ConversionError, match=r"no known type has fingerprint 0x.*type_paths"):
        next(reader.decode_all())
    with pytest.raises(ConversionError, match=r"channel 'JOINT_TEST' holds unknown .*not a softprop"):
        reader.messages(["JOINT_TEST"])


def test_user_types_without_lcm_gen_fail_saying_what_to_install(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    monkeypatch.setattr(lcm, "LCM_BIN_DIR", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ConversionError, match=r"lcm-gen is not installed.*pip install lcm"):
        find_lcm_gen()


def test_a_32fc1_depth_in_metres_reads_like_a_16uc1_depth_in_millimetres(tmp_path: Path) -> None:
    metres = np.array([[0.5, np.nan], [np.inf, 1.25]], dtype="<f4")
    depth = depth_t()
    depth.utime, depth.timestamp_ns, depth.frame_id = 7, 7_000, "kinect0"
    depth.width, depth.height, depth.encoding, depth.depth_scale_mm = 2, 2, "32FC1", 1.0
    depth.data = metres.tobytes()
    depth.size = len(depth.data)
    path = write_log(tmp_path / "float-depth", [("KINECT0_DEPTH", depth)])
    [message] = LcmLogReader(path).messages(["KINECT0_DEPTH"])
    assert isinstance(message, DepthMessage) and message.depth.dtype == np.float32
    millimetres = message.depth * message.depth_scale_mm
    np.testing.assert_array_equal(millimetres, [[500.0, 0.0], [0.0, 1250.0]])  # no return is 0, as in 16UC1
