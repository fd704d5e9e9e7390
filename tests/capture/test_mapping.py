"""mapping.toml round-trips exactly, and a bad file is refused naming the file and the key."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from builders import rigid

from softprop_data.capture.mapping import (
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    SessionMapping,
    SourceMapping,
    StreamMapping,
    SyncMapping,
    TagMapping,
    ViewMapping,
)
from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.mapping_writer import write_mapping
from softprop_data.errors import SchemaError, VersionError
from softprop_data.records.dataset import Registration

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib


def mapping(**changes: object) -> CaptureMapping:
    cameras = (
        CameraMapping("cam1", "/cam1/image", "/cam1/camera_info", rigid(0.3, (1.0, 2.0, 3.0)), "cam1"),
        CameraMapping("cam0", "/cam0/image/compressed", "/cam0/camera_info", rigid(-1.1, (0.1, 0.2, 0.30000001))),
    )
    fields: dict[str, object] = {
        "source": SourceMapping("rosbag2", "ab" * 32, "mcap", "m", "unit test", {"lamp": "on"}),
        "body": BodyMapping(
            "ball",
            20.0,
            "body_prototype.ply",
            np.array([0.1, -2.0, 3.5]),
            12.25,
            BodyPoseMapping(
                "tag", family="tag36h11", size_mm=9.5, tags=(TagMapping(4, rigid(0.2)), TagMapping(1, rigid(0.9)))
            ),
            rest_shape="rest.ply",
        ),
        "cameras": cameras,
        "views": (
            ViewMapping(
                "kinect1",
                "/kinect1/depth",
                "/kinect1/camera_info",
                rigid(2.0, (400.0, 0.0, -300.0)),
                Registration("icp", 0.93, 1.25),
                0.5,
                color="/kinect1/color",
                extrinsics="/tf_static",
            ),
            ViewMapping("kinect0", "/k0/depth", "/k0/info", np.eye(4), Registration("calibration")),
        ),
        "sessions": (
            SessionMapping("s02", "s02", "compliant", "bob", "2026-01-03", "second", {"hands": [1, 2]}, {"x": 1}),
            SessionMapping("s01", "s01", "free", message_counts={"cam1/image": 3}),
        ),
        "sync": SyncMapping("/cam1/image", 12.5),
        "streams": (
            StreamMapping("cam1/image", "/cam1/image", "sensor_msgs/msg/Image", "image", "internal:cam1", "cam1", 30.0),
            StreamMapping(
                "tf/kinect1",
                "/tf_static",
                "tf2_msgs/msg/TFMessage",
                "pose",
                "extrinsics:kinect1",
                "",
                0.0,
                "world",
                "kinect1",
            ),
        ),
    }
    fields.update(changes)
    return CaptureMapping(**fields)  # type: ignore[arg-type]


def as_plain(value: object) -> object:
    """Dataclasses and arrays as plain Python values, so that two mappings compare with ==."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {field.name: as_plain(getattr(value, field.name)) for field in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return [as_plain(item) for item in value]
    if isinstance(value, dict):
        return {key: as_plain(item) for key, item in value.items()}
    return value


@pytest.fixture
def written(tmp_path: Path) -> Path:
    path = tmp_path / "mapping.toml"
    write_mapping(path, mapping())
    return path


def edited(path: Path, old: str, new: str, *, count: int = 1) -> Path:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, count))
    return path


def test_what_is_written_reads_back_equal_in_the_same_order(written: Path) -> None:
    read = read_mapping(written)
    assert as_plain(read) == as_plain(mapping())
    assert [camera.name for camera in read.cameras] == ["cam1", "cam0"]
    assert [session.id for session in read.sessions] == ["s02", "s01"]
    assert read.cameras[1].T_body_camera[2, 3] == 0.30000001  # floats are kept to the last bit


def test_writing_what_was_read_gives_the_same_file(written: Path, tmp_path: Path) -> None:
    again = tmp_path / "again.toml"
    write_mapping(again, read_mapping(written))
    assert again.read_bytes() == written.read_bytes()
    assert not list(tmp_path.glob("*.partial"))


def test_the_file_is_readable_toml_with_one_matrix_row_per_line(written: Path) -> None:
    text = written.read_text()
    assert text.startswith("# softprop capture mapping 1.0.0")
    assert "[cameras.cam1]" in text and '[streams."cam1/image"]' in text and "[[body.pose.tags]]" in text
    assert re.search(r"T_body_camera = \[\n    \[[^\n]+, [^\n]+, [^\n]+, 1\.0\],\n", text)


def test_a_static_pose_round_trips_and_optional_keys_take_their_defaults(tmp_path: Path) -> None:
    path = tmp_path / "mapping.toml"
    body = dataclasses.replace(mapping().body, pose=BodyPoseMapping("static", T_world_body=rigid(0.4)), rest_shape=None)
    write_mapping(path, mapping(body=body, streams=()))
    edited(path, '[sync]\nreference = "/cam1/image"\ntolerance_ms = 12.5\n', "")
    read = read_mapping(path)
    np.testing.assert_array_equal(read.body.pose.T_world_body, rigid(0.4))
    assert (read.body.rest_shape, read.streams) == (None, ())
    assert read.sync == SyncMapping("/cam1/image", 20.0)  # the first camera, 20 ms without a known rate


def test_a_hand_written_mapping_without_order_keeps_the_file_order(written: Path) -> None:
    text = re.sub(r"\[order\]\n(.+\n)+?\n", "", written.read_text())
    written.write_text(text)
    read = read_mapping(written)
    assert [camera.name for camera in read.cameras] == ["cam1", "cam0"]


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('image = "/cam1/image"\n', "", r"required key 'cameras.cam1.image' is missing"),
        ("depth_scale_mm = 0.5", "depth_scale_mm = -0.5", r"key 'views.kinect1.depth_scale_mm' must be positive"),
        ('deformation = "free"', 'deformation = "squashed"', r"key 'sessions.s01.deformation' is 'squashed', not one"),
        ("scale = 12.25", 'scale = "big"', r"key 'body.normalization.scale' must be a finite number"),
        ("[sync]", "[sync]\ntolerence_ms = 3", r"unknown key 'sync.tolerence_ms'"),
        ("[cameras.cam1]", "[cameras.cam1]\nexposure = 3", r"unknown key 'cameras.cam1.exposure'"),
        ('storage = "mcap"\n', "", r"key 'source.storage' is required for rosbag2"),
        ('recording = "s02"', 'recording = "../elsewhere/s02"', r"key 'sessions.s02.recording' .* relative path"),
        ('prototype = "body_prototype.ply"', 'prototype = "/abs/p.ply"', r"key 'body.prototype' .* relative path"),
        ('cameras = ["cam1", "cam0"]', 'cameras = ["cam1"]', r"key 'order.cameras' must list each"),
        ('metadata = "{\\"hands', 'metadata = "[\\"hands', r"key 'sessions.s02.metadata' is not valid JSON"),
        ("[cameras.cam1]", '[cameras."cam 1"]\nimage = "x"\n[cameras.cam1]', r"key 'cameras.cam 1' is not a name"),
        ("id = 4", "id = -4", r"key 'body.pose.tags\[0\].id' must be an integer"),
    ],
)
def test_bad_values_are_refused_naming_the_file_and_the_key(written: Path, old: str, new: str, message: str) -> None:
    edited(written, old, new)
    with pytest.raises(SchemaError, match=message) as caught:
        read_mapping(written)
    assert str(written) in str(caught.value)


def test_matrices_that_are_not_rigid_or_not_4x4_are_refused(written: Path) -> None:
    text = written.read_text()
    first_row = re.search(r"T_body_camera = \[\n    (\[[^\n]+\]),", text)
    assert first_row is not None
    written.write_text(text.replace(first_row[1], "[2.0, 0.0, 0.0, 1.0]", 1))
    with pytest.raises(SchemaError, match=r"key 'cameras.cam1.T_body_camera' is not a rigid transform"):
        read_mapping(written)
    written.write_text(text.replace(first_row[1], "[1.0, 0.0, 0.0]", 1))
    with pytest.raises(SchemaError, match=r"key 'cameras.cam1.T_body_camera' must be an array of numbers of shape"):
        read_mapping(written)


def test_a_newer_minor_or_another_major_version_asks_to_upgrade(written: Path) -> None:
    edited(written, 'mapping_version = "1.0.0"', 'mapping_version = "1.1.0"')
    with pytest.raises(VersionError, match="upgrade softprop-data"):
        read_mapping(written)
    edited(written, 'mapping_version = "1.1.0"', 'mapping_version = "2.0.0"')
    with pytest.raises(VersionError, match="upgrade softprop-data"):
        read_mapping(written)
    edited(written, 'mapping_version = "2.0.0"', 'mapping_version = "1.0.7"')
    assert read_mapping(written).version == "1.0.7"


def test_missing_and_non_toml_files_are_refused_with_the_path(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"absent.toml: cannot read the mapping file"):
        read_mapping(tmp_path / "absent.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[cameras\n")
    with pytest.raises(SchemaError, match=r"broken.toml: the mapping file is not valid TOML"):
        read_mapping(broken)


def test_the_example_in_the_specification_reads_and_follows_the_json_schema(tmp_path: Path) -> None:
    schemas = Path(__file__).resolve().parents[2] / "schemas"
    example = re.search(r"```toml\n(.*?)```", (schemas / "mapping-1.0.md").read_text(), re.DOTALL)
    assert example is not None
    (tmp_path / "mapping.toml").write_text(example[1])
    read = read_mapping(tmp_path / "mapping.toml")
    assert [camera.image for camera in read.cameras] == ["/cam0/image", "/cam1/image/compressed"]
    assert read.body.pose.tags[0].T_body_tag[2, 3] == 30.0
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(tomllib.loads(example[1]), json.loads((schemas / "mapping-1.0.json").read_text()))


def test_view_processing_and_the_missing_tag_policy_round_trip(tmp_path: Path) -> None:
    from softprop_data.capture.mapping import ProcessingMapping

    processing = ProcessingMapping(
        range_mm=(300.0, 2500.0),
        box_mm=np.array([[-200.0, -200.0, -250.0], [200.0, 200.0, 250.0]]),
        background_hsv=np.array([[40.0, 80.0, 40.0], [85.0, 255.0, 255.0]]),
        glove_hsv=(np.array([[100.0, 80.0, 40.0], [130.0, 255.0, 255.0]]),),
        outlier_neighbours=0,
        max_points=2048,
        downsample="voxel",
        seed=7,
    )
    original = mapping()
    views = (dataclasses.replace(original.views[0], processing=processing), original.views[1])
    body = dataclasses.replace(original.body, pose=dataclasses.replace(original.body.pose, on_missing="mark"))
    path = tmp_path / "mapping.toml"
    write_mapping(path, dataclasses.replace(original, views=views, body=body))
    read = read_mapping(path)
    assert as_plain(read.views[0].processing) == as_plain(processing)
    assert read.views[1].processing is None
    assert read.body.pose.on_missing == "mark"


def test_processing_with_a_bad_range_is_refused_naming_the_key(tmp_path: Path) -> None:
    path = tmp_path / "mapping.toml"
    write_mapping(path, mapping())
    text = path.read_text().replace(
        "[views.kinect1.registration]",
        "[views.kinect1.processing]\nrange_mm = [900.0, 100.0]\n\n[views.kinect1.registration]",
    )
    path.write_text(text)
    with pytest.raises(SchemaError, match=r"views\.kinect1\.processing\.range_mm"):
        read_mapping(path)
