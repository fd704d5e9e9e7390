"""The export folder: created whole or not at all, never over a user's files, with a complete mapping."""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from simulate.export_builders import SHA, STREAMS, T_WORLD_KINECT, by_stream, rig, session, sessions

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.ply import read_ply
from softprop_data.errors import ConversionError, SoftPropError
from softprop_data.records.messages import DepthMessage, ImageMessage, Message
from softprop_data.simulate.export import export_recording
from softprop_data.simulate.recording import SessionRecording

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

FORMATS = ("raw", "rosbag1", "rosbag2", "mcap", "lcm")


def with_messages(recording: SessionRecording, messages: list[Message] | Iterator[Message]) -> SessionRecording:
    items = list(messages)
    return dataclasses.replace(recording, messages=lambda: iter(items))


def failing(recording: SessionRecording, after: int) -> SessionRecording:
    def messages() -> Iterator[Message]:
        for count, message in enumerate(recording.messages()):
            if count == after:
                raise RuntimeError("the simulator crashed")
            yield message

    return dataclasses.replace(recording, messages=messages)


def siblings(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.parent.iterdir())


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_failure_in_the_middle_leaves_no_destination_folder(tmp_path: Path, fmt: str) -> None:
    destination = tmp_path / "export"
    with pytest.raises(RuntimeError, match="crashed"):
        export_recording(destination, fmt, rig(), [session(0), failing(session(1), 10)], source_sha256=SHA)  # type: ignore[arg-type]
    assert siblings(destination) == []


def test_a_failed_overwrite_keeps_the_previous_export(tmp_path: Path) -> None:
    destination = export_recording(tmp_path / "export", "lcm", rig(), [session(0)], source_sha256=SHA)
    before = sorted(path.name for path in destination.iterdir())
    with pytest.raises(RuntimeError):
        export_recording(destination, "lcm", rig(), [failing(session(1), 3)], source_sha256=SHA, overwrite=True)
    assert sorted(path.name for path in destination.iterdir()) == before
    assert siblings(destination) == ["export"]


def test_a_non_empty_folder_is_refused_unless_overwrite_and_then_replaced(tmp_path: Path) -> None:
    destination = tmp_path / "export"
    destination.mkdir()
    (destination / "notes.txt").write_text("mine")
    with pytest.raises(ConversionError, match=r"export exists and is not empty.*overwrite=True"):
        export_recording(destination, "raw", rig(), [session(0)], source_sha256=SHA)
    assert (destination / "notes.txt").read_text() == "mine"
    export_recording(destination, "raw", rig(), [session(0)], source_sha256=SHA, overwrite=True)
    assert not (destination / "notes.txt").exists()
    assert (destination / "mapping.toml").is_file()
    assert siblings(destination) == ["export"]


def test_an_empty_existing_folder_is_used_and_missing_parents_are_created(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    assert (
        export_recording(tmp_path / "empty", "lcm", rig(), [session(0)], source_sha256=SHA) / "s01.lcmlog"
    ).is_file()
    nested = export_recording(tmp_path / "a" / "b", "lcm", rig(), [session(0)], source_sha256=SHA)
    assert (nested / "mapping.toml").is_file()


def test_progress_is_told_of_every_message(tmp_path: Path) -> None:
    calls: list[int] = []
    export_recording(tmp_path / "export", "raw", rig(), sessions(), source_sha256=SHA, progress=calls.append)
    assert sum(calls) == sum(len(messages) for recording in sessions() for messages in by_stream(recording).values())


def test_the_mapping_describes_the_rig_and_sessions_completely(tmp_path: Path) -> None:
    given = rig()
    folder = export_recording(tmp_path / "export", "rosbag1", given, sessions(), source_sha256=SHA)
    mapping = read_mapping(folder / "mapping.toml")
    assert mapping.source.sha256 == SHA
    assert mapping.source.rig_metadata == {"lighting": "lab", "tags": [1, 2]}
    assert [camera.name for camera in mapping.cameras] == ["cam0", "cam1"]
    for camera, original in zip(mapping.cameras, given.cameras, strict=True):
        np.testing.assert_array_equal(camera.T_body_camera, original.pose)
    assert (mapping.cameras[0].image, mapping.cameras[0].camera_info) == ("/cam0/image", "/cam0/camera_info")
    assert mapping.cameras[1].image == "/cam1/image/compressed"
    [view] = mapping.views
    assert (view.depth, view.color, view.camera_info, view.cloud) == (
        "/kinect0/depth",
        "/kinect0/color",
        "/kinect0/camera_info",
        "/kinect0/points",
    )
    assert (view.extrinsics, view.depth_scale_mm, view.registration.method) == ("/tf_static", 1.0, "simulator")
    np.testing.assert_array_equal(view.T_world_view, T_WORLD_KINECT)
    body = mapping.body
    assert (body.name, body.size_mm, body.normalization_scale) == ("test-ball", 22.6, 13.75)
    np.testing.assert_array_equal(body.normalization_center, [0.25, -0.5, 1.0])
    assert body.pose.source == "static" and body.pose.topic == "/body/pose"
    np.testing.assert_array_equal(body.pose.T_world_body, given.static_body_pose)
    np.testing.assert_array_equal(read_ply(folder / body.prototype).points, given.prototype)
    assert body.rest_shape is not None
    rest = read_ply(folder / body.rest_shape)
    np.testing.assert_array_equal(rest.points, given.rest_shape)
    np.testing.assert_array_equal(rest.faces, given.rest_faces)
    first, second = mapping.sessions
    assert (first.id, first.deformation, first.operator, first.date, first.notes) == (
        "s01",
        "free",
        "alice",
        "2026-01-02",
        "first",
    )
    assert (second.metadata, second.capture_metadata) == ({"hands": [1, 2]}, {"rig": "unit-test", "index": 1})
    assert second.message_counts["cam0/image"] == 4 and second.message_counts["tf/kinect0"] == 1
    assert [stream.name for stream in mapping.streams] == [spec.name for spec in STREAMS]
    assert (mapping.sync.reference, mapping.sync.tolerance_ms) == ("/cam0/image", pytest.approx(500 / 30))


def test_tag_pose_rigs_record_the_tag_layout(tmp_path: Path) -> None:
    given = rig(pose_source="tag")
    mapping = read_mapping(
        export_recording(tmp_path / "e", "lcm", given, sessions(), source_sha256=SHA) / "mapping.toml"
    )
    pose = mapping.body.pose
    assert (pose.source, pose.family, pose.size_mm, pose.T_world_body) == ("tag", "tag36h11", 12.5, None)
    assert [tag.id for tag in pose.tags] == [0, 3]
    assert given.tags is not None
    np.testing.assert_array_equal(pose.tags[1].T_body_tag, given.tags.poses[3])


def test_exported_mappings_follow_the_json_schema(tmp_path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((Path(__file__).resolve().parents[2] / "schemas" / "mapping-1.0.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for fmt, given in (("mcap", rig()), ("raw", rig(pose_source="tag"))):
        folder = export_recording(tmp_path / fmt, fmt, given, sessions(), source_sha256=SHA)  # type: ignore[arg-type]
        document = tomllib.loads((folder / "mapping.toml").read_text())
        jsonschema.validate(document, schema)


def test_messages_on_undeclared_streams_are_refused_naming_the_stream(tmp_path: Path) -> None:
    recording = session(0)
    stray = ImageMessage("cam9/image", 5, "cam9", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ConversionError, match=r"session s01, stream 'cam9/image' at 5 ns.*CaptureHeader.streams"):
        export_recording(tmp_path / "e", "raw", rig(), [with_messages(recording, [stray])], source_sha256=SHA)
    assert not (tmp_path / "e").exists()


def test_float_depth_and_a_depth_scale_the_rig_does_not_know_are_refused(tmp_path: Path) -> None:
    recording = session(0)
    float_depth = DepthMessage("kinect0/depth", 7, "kinect0", np.ones((7, 10), np.float32))
    with pytest.raises(ConversionError, match=r"kinect0/depth.*uint16"):
        export_recording(tmp_path / "e", "mcap", rig(), [with_messages(recording, [float_depth])], source_sha256=SHA)
    scaled = DepthMessage("kinect0/depth", 7, "kinect0", np.ones((7, 10), np.uint16), 0.5)
    with pytest.raises(ConversionError, match=r"depth_scale_mm 0.5 differs from the rig view's 1.0"):
        export_recording(tmp_path / "e", "lcm", rig(), [with_messages(recording, [scaled])], source_sha256=SHA)


def test_rigs_and_headers_the_mapping_could_not_describe_are_refused_before_writing(tmp_path: Path) -> None:
    recording = session(0)
    no_info = dataclasses.replace(
        recording,
        header=dataclasses.replace(recording.header, streams=tuple(s for s in STREAMS if s.name != "cam1/camera_info")),
    )
    with pytest.raises(ConversionError, match=r"camera 'cam1' has no camera_info stream"):
        export_recording(tmp_path / "e", "raw", rig(), [no_info], source_sha256=SHA)
    with pytest.raises(ConversionError, match="session ids repeat"):
        export_recording(tmp_path / "e", "raw", rig(), [recording, recording], source_sha256=SHA)
    with pytest.raises(ConversionError, match="source_sha256"):
        export_recording(tmp_path / "e", "raw", rig(), [recording], source_sha256="abc")
    with pytest.raises(ConversionError, match="unknown export format 'bag'"):
        export_recording(tmp_path / "e", "bag", rig(), [recording], source_sha256=SHA)  # type: ignore[arg-type]
    assert not (tmp_path / "e").exists()


def test_a_stream_switching_between_raw_and_encoded_images_is_refused_for_ros(tmp_path: Path) -> None:
    expected = by_stream(session(0))
    raw, encoded = expected["cam0/image"][0], expected["cam1/image"][0]
    mixed = [raw, dataclasses.replace(encoded, stream="cam0/image", time_ns=raw.time_ns + 1)]
    with pytest.raises(SoftPropError, match=r"stream 'cam0/image'.*keep every image of a stream raw"):
        export_recording(tmp_path / "e", "rosbag2", rig(), [with_messages(session(0), mixed)], source_sha256=SHA)
    assert siblings(tmp_path / "e") == []
