"""LCM exports read back with lcm.EventLog and the generated types give back every message exactly."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import lcm
import numpy as np
import pytest
from simulate.export_builders import SHA, by_stream, rig, sessions

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.lcmtypes.softprop import camera_info_t, cloud_t, depth_t, image_t, pose_t
from softprop_data.records.messages import EncodedImage
from softprop_data.simulate.export import export_recording

REPOSITORY = Path(__file__).resolve().parents[2]
CHANNELS = {
    "cam0/image": ("CAM0_IMAGE", image_t),
    "cam0/camera_info": ("CAM0_CAMERA_INFO", camera_info_t),
    "cam1/image": ("CAM1_IMAGE", image_t),
    "cam1/camera_info": ("CAM1_CAMERA_INFO", camera_info_t),
    "kinect0/depth": ("KINECT0_DEPTH", depth_t),
    "kinect0/color": ("KINECT0_COLOR", image_t),
    "kinect0/camera_info": ("KINECT0_CAMERA_INFO", camera_info_t),
    "kinect0/points": ("KINECT0_POINTS", cloud_t),
    "tf/kinect0": ("TF_KINECT0", pose_t),
    "body/pose": ("BODY_POSE", pose_t),
}


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_recording(tmp_path_factory.mktemp("lcm") / "out", "lcm", rig(), sessions(), source_sha256=SHA)


def read_log(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """channel -> [(event utime, decoded message)]."""
    decoders = dict(CHANNELS.values())
    channels: dict[str, list[tuple[int, Any]]] = {}
    log = lcm.EventLog(str(path), "r")
    for event in log:
        channels.setdefault(event.channel, []).append((event.timestamp, decoders[event.channel].decode(event.data)))
    log.close()
    return channels


def test_each_session_becomes_one_log_named_in_the_mapping(export: Path) -> None:
    assert sorted(path.name for path in export.iterdir()) == [
        "body_prototype.ply",
        "body_rest.ply",
        "mapping.toml",
        "s01.lcmlog",
        "s02.lcmlog",
    ]
    mapping = read_mapping(export / "mapping.toml")
    assert (mapping.source.kind, mapping.source.length_unit) == ("lcm", "mm")
    assert [camera.image for camera in mapping.cameras] == ["CAM0_IMAGE", "CAM1_IMAGE"]
    assert (mapping.views[0].depth, mapping.views[0].color) == ("KINECT0_DEPTH", "KINECT0_COLOR")
    assert mapping.streams[0].type == "softprop.image_t"


def test_channels_counts_and_stamps_come_back_exactly(export: Path) -> None:
    for session in sessions():
        channels = read_log(export / f"{session.info.id}.lcmlog")
        expected = by_stream(session)
        assert set(channels) == {channel for channel, _ in CHANNELS.values()}
        for stream, messages in expected.items():
            got = channels[CHANNELS[stream][0]]
            assert len(got) == len(messages)
            for (utime, message), original in zip(got, messages, strict=True):
                assert message.timestamp_ns == original.time_ns
                assert utime == message.utime == original.time_ns // 1000


def test_pixels_depth_clouds_calibration_and_poses_come_back_exactly(export: Path) -> None:
    channels = read_log(export / "s01.lcmlog")
    expected = by_stream(sessions()[0])
    for original, (_, message) in zip(expected["cam0/image"], channels["CAM0_IMAGE"], strict=True):
        assert (message.encoding, message.width, message.height, message.frame_id) == ("rgb8", 8, 6, "cam0")
        np.testing.assert_array_equal(np.frombuffer(message.data, np.uint8).reshape(6, 8, 3), original.image)
    for original, (_, message) in zip(expected["cam1/image"], channels["CAM1_IMAGE"], strict=True):
        assert isinstance(original.image, EncodedImage)
        assert (message.encoding, message.data) == ("png", original.image.data)
    for original, (_, message) in zip(expected["kinect0/depth"], channels["KINECT0_DEPTH"], strict=True):
        assert (message.encoding, message.depth_scale_mm) == ("16UC1", 1.0)
        np.testing.assert_array_equal(np.frombuffer(message.data, "<u2").reshape(7, 10), original.depth)
    for original, (_, message) in zip(expected["kinect0/points"], channels["KINECT0_POINTS"], strict=True):
        np.testing.assert_array_equal(np.asarray(message.xyz, np.float32).reshape(-1, 3), original.points)
        np.testing.assert_array_equal(np.frombuffer(message.rgb, np.uint8).reshape(-1, 3), original.colors)
    [original_info] = expected["cam1/camera_info"]
    [(_, info)] = channels["CAM1_CAMERA_INFO"]
    assert (info.width, info.height, info.distortion_model) == (8, 6, "plumb_bob")
    np.testing.assert_array_equal(np.asarray(info.intrinsics), original_info.info.intrinsics)
    np.testing.assert_array_equal(info.distortion, original_info.info.distortion)
    [(_, extrinsics)] = channels["TF_KINECT0"]
    assert (extrinsics.parent_frame, extrinsics.child_frame) == ("world", "kinect0")
    np.testing.assert_array_equal(np.asarray(extrinsics.matrix), expected["tf/kinect0"][0].matrix)  # mm


def test_generated_lcm_types_are_what_lcm_gen_writes_from_the_schemas(tmp_path: Path) -> None:
    generator = Path(sys.executable).parent / "lcm-gen"
    if not generator.exists():
        generator = Path(shutil.which("lcm-gen") or "")
    if not generator.is_file():
        pytest.skip("lcm-gen is not installed (it comes with the lcm wheel)")
    definitions = sorted((REPOSITORY / "schemas" / "lcm").glob("*.lcm"))
    subprocess.run([str(generator), "-p", "--ppath", str(tmp_path), *map(str, definitions)], check=True)
    committed = REPOSITORY / "softprop_data" / "lcmtypes" / "softprop"
    generated = {path.name: path.read_text() for path in (tmp_path / "softprop").iterdir()}
    assert sorted(generated) == sorted(path.name for path in committed.glob("*.py"))
    for name, text in generated.items():
        assert (committed / name).read_text() == text, (
            f"{name} differs: run .venv/bin/lcm-gen -p --ppath softprop_data/lcmtypes schemas/lcm/*.lcm"
        )
