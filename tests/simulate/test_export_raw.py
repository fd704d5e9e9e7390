"""Raw capture folders read back with cv2, csv and json give back every message exactly."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from simulate.export_builders import SHA, STREAMS, by_stream, rig, sessions

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.ply import read_ply
from softprop_data.records.messages import EncodedImage
from softprop_data.simulate.export import export_recording


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_recording(tmp_path_factory.mktemp("raw") / "out", "raw", rig(), sessions(), source_sha256=SHA)


def index(folder: Path) -> list[dict[str, str]]:
    with (folder / "index.csv").open(newline="") as stream:
        return list(csv.DictReader(stream))


def test_each_session_is_a_folder_described_by_capture_json(export: Path) -> None:
    mapping = read_mapping(export / "mapping.toml")
    assert [session.recording for session in mapping.sessions] == ["s01", "s02"]
    assert (mapping.source.kind, mapping.source.length_unit) == ("raw", "mm")
    assert mapping.cameras[0].image == "cam0/image"
    description = json.loads((export / "s02" / "capture.json").read_text())
    assert (description["format"], description["version"], description["session"]) == (
        "softprop-raw-capture",
        "1.0.0",
        "s02",
    )
    assert [stream["name"] for stream in description["streams"]] == [spec.name for spec in STREAMS]
    assert description["streams"][0]["folder"] == "streams/cam0/image"
    assert description["metadata"] == {"rig": "unit-test", "index": 1}


def test_every_stream_has_an_index_with_the_exact_stamps(export: Path) -> None:
    for session in sessions():
        expected = by_stream(session)
        for spec in STREAMS:
            rows = index(export / session.info.id / "streams" / spec.name)
            assert [int(row["time_ns"]) for row in rows] == [message.time_ns for message in expected[spec.name]]


def test_images_are_rgb_pngs_and_encoded_images_keep_their_bytes(export: Path) -> None:
    expected = by_stream(sessions()[0])
    folder = export / "s01" / "streams" / "cam0" / "image"
    rows = index(folder)
    assert rows[0] == {"time_ns": str(expected["cam0/image"][0].time_ns), "frame_id": "cam0", "file": "000000.png"}
    for row, original in zip(rows, expected["cam0/image"], strict=True):
        bgr = cv2.imread(str(folder / row["file"]), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), original.image)
    folder = export / "s01" / "streams" / "cam1" / "image"
    for row, original in zip(index(folder), expected["cam1/image"], strict=True):
        assert isinstance(original.image, EncodedImage)
        assert (folder / row["file"]).read_bytes() == original.image.data
    folder = export / "s01" / "streams" / "kinect0" / "color"
    for row, original in zip(index(folder), expected["kinect0/color"], strict=True):
        bgr = cv2.imread(str(folder / row["file"]), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(bgr[..., ::-1], original.image)


def test_depth_is_16_bit_png_in_depth_units_with_its_scale(export: Path) -> None:
    folder = export / "s01" / "streams" / "kinect0" / "depth"
    for row, original in zip(index(folder), by_stream(sessions()[0])["kinect0/depth"], strict=True):
        depth = cv2.imread(str(folder / row["file"]), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16
        np.testing.assert_array_equal(depth, original.depth)
        assert float(row["depth_scale_mm"]) == original.depth_scale_mm


def test_calibration_poses_and_clouds_come_back_exactly(export: Path) -> None:
    expected = by_stream(sessions()[0])
    folder = export / "s01" / "streams"
    [row] = index(folder / "cam1" / "camera_info")
    info = json.loads((folder / "cam1" / "camera_info" / row["file"]).read_text())
    original = expected["cam1/camera_info"][0].info
    assert (info["width"], info["height"], info["distortion_model"]) == (8, 6, "plumb_bob")
    np.testing.assert_array_equal(info["intrinsics"], original.intrinsics)
    np.testing.assert_array_equal(info["distortion"], original.distortion)
    [pose] = index(folder / "tf" / "kinect0")
    assert (pose["parent_frame"], pose["child_frame"]) == ("world", "kinect0")
    matrix = np.array([float(pose[f"m{row}{column}"]) for row in range(4) for column in range(4)]).reshape(4, 4)
    np.testing.assert_array_equal(matrix, expected["tf/kinect0"][0].matrix)
    for row, original_cloud in zip(index(folder / "kinect0" / "points"), expected["kinect0/points"], strict=True):
        cloud = read_ply(folder / "kinect0" / "points" / row["file"])
        np.testing.assert_array_equal(cloud.points, original_cloud.points)
        np.testing.assert_array_equal(cloud.colors, original_cloud.colors)
