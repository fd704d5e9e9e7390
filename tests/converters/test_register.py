"""`softprop-data register`: view extrinsics by ICP on a recorded target, into a new mapping."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.cli import main
from softprop_data.simulate.geometry import axis_angle, intrinsics_from_fov, look_at, rigid
from softprop_data.simulate.meshes import TriangleMesh
from softprop_data.simulate.render import FrameScene, KinectNoise, render_external

RESOLUTION = (320, 240)
INTRINSICS = intrinsics_from_fov(*RESOLUTION, 58.0)
IDENTITY = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"


def box_target() -> TriangleMesh:
    """A 400 x 300 x 240 mm box: seen at a corner, three faces pin every degree of freedom."""
    hx, hy, hz = 200.0, 150.0, 120.0
    vertices = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]]
    faces += [[2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return TriangleMesh(vertices, np.array(faces, dtype=np.int32))


def matrix_text(matrix: np.ndarray) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in matrix) + "]"


def write_target_recording(folder: Path, guess_error: tuple[float, float]) -> dict[str, np.ndarray]:
    """A raw capture of the box from two views, and a mapping whose second guess is off; returns the truth."""
    nothing = TriangleMesh(np.array([[0.0, 0.0, -1e5], [1.0, 0.0, -1e5], [0.0, 1.0, -1e5]]), np.array([[0, 1, 2]]))
    scene = FrameScene(box_target(), None, nothing, None, np.eye(4))
    corner = np.array([-1.0, -1.0, 1.0]) / np.sqrt(3.0)
    rng = np.random.default_rng(0)
    session = folder / "target"
    streams, truth = [], {}
    for name, azimuth in (("kinect0", -12.0), ("kinect1", 12.0)):
        truth[name] = look_at(axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(azimuth)) @ corner * 900.0, np.zeros(3))
        depth_folder = session / "streams" / name / "depth"
        info_folder = session / "streams" / name / "camera_info"
        depth_folder.mkdir(parents=True)
        info_folder.mkdir(parents=True)
        rows = []
        for index in range(3):
            render = render_external(
                scene, (200, 200, 200), INTRINSICS, RESOLUTION, truth[name], rng, KinectNoise(), 10**7
            )
            cv2.imwrite(
                str(depth_folder / f"{index:06d}.png"), np.where(render.visibility, render.depth, 0).astype(np.uint16)
            )
            rows.append([1_000_000_000 + index * 33_333_333, name, f"{index:06d}.png", 1.0])
        with (depth_folder / "index.csv").open("w", newline="") as handle:
            csv.writer(handle, lineterminator="\n").writerows(
                [["time_ns", "frame_id", "file", "depth_scale_mm"], *rows]
            )
        info = {
            "width": RESOLUTION[0],
            "height": RESOLUTION[1],
            "intrinsics": INTRINSICS.tolist(),
            "distortion": [0.0] * 5,
            "distortion_model": "plumb_bob",
        }
        (info_folder / "000000.json").write_text(json.dumps(info))
        (info_folder / "index.csv").write_text(f"time_ns,frame_id,file\n1000000000,{name},000000.json\n")
        for kind, sub in (("depth", "depth"), ("camera_info", "camera_info")):
            streams.append(
                {
                    "name": f"{name}/{sub}",
                    "kind": kind,
                    "frame_id": name,
                    "rate_hz": 30.0,
                    "role": f"external:{name}",
                    "folder": f"streams/{name}/{sub}",
                }
            )
    capture = {
        "format": "softprop-raw-capture",
        "version": "1.0.0",
        "session": "target",
        "streams": streams,
        "metadata": {},
    }
    (session / "capture.json").write_text(json.dumps(capture))
    degrees, millimetres = guess_error
    guess = truth["kinect1"] @ rigid(
        axis_angle(np.array([0.3, 1.0, 0.2]), np.radians(degrees)), np.array([millimetres, 0.0, 0.0])
    )
    views = ""
    for name, pose in (("kinect0", truth["kinect0"]), ("kinect1", guess)):
        views += f'[views.{name}]\ndepth = "{name}/depth"\ncamera_info = "{name}/camera_info"\n'
        views += f"T_world_view = {matrix_text(pose)}\n"
        views += f'[views.{name}.registration]\nmethod = "calibration"\n'
    (folder / "mapping.toml").write_text(
        f"""mapping_version = "1.0.0"
[source]
kind = "raw"
sha256 = "{"0" * 64}"
[sync]
reference = "kinect0/depth"
[body]
name = "target"
size_mm = 400.0
prototype = "prototype.ply"
[body.normalization]
center = [0.0, 0.0, 0.0]
scale = 300.0
[body.pose]
source = "static"
T_world_body = {IDENTITY}
[cameras.kinect0]
image = "kinect0/depth"
camera_info = "kinect0/camera_info"
T_body_camera = {IDENTITY}
{views}[sessions.target]
recording = "target"
deformation = "free"
"""
    )
    return truth


def test_register_recovers_the_second_views_extrinsics_and_records_the_provenance(tmp_path: Path) -> None:
    truth = write_target_recording(tmp_path / "capture", (3.0, 25.0))
    output = tmp_path / "registered.toml"
    result = CliRunner().invoke(main, ["register", str(tmp_path / "capture"), "-o", str(output), "--json"])
    assert result.exit_code == 0, result.output
    mapping = read_mapping(output)
    found = {view.name: view for view in mapping.views}
    assert np.linalg.norm(found["kinect1"].T_world_view[:3, 3] - truth["kinect1"][:3, 3]) < 2.0
    assert found["kinect1"].registration.method == "icp"
    assert found["kinect1"].registration.fitness > 0.9
    assert json.loads(result.output)["kinect1"]["rmse_mm"] < 5.0


def test_icp_that_cannot_fit_is_refused_with_its_fitness(tmp_path: Path) -> None:
    write_target_recording(tmp_path / "capture", (60.0, 400.0))
    result = CliRunner().invoke(main, ["register", str(tmp_path / "capture"), "-o", str(tmp_path / "out.toml")])
    assert result.exit_code == 1
    assert "kinect1" in result.output and "fitness" in result.output
    assert not (tmp_path / "out.toml").exists()


@pytest.mark.parametrize("topic", ["kinect1/camera_info", "kinect1/depth"])
def test_a_view_topic_missing_from_the_recording_is_named(tmp_path: Path, topic: str) -> None:
    write_target_recording(tmp_path / "capture", (3.0, 25.0))
    mapping = tmp_path / "capture" / "mapping.toml"
    mapping.write_text(mapping.read_text().replace(f'"{topic}"', '"nowhere/x"'))
    result = CliRunner().invoke(main, ["register", str(tmp_path / "capture"), "-o", str(tmp_path / "out.toml")])
    assert result.exit_code == 1 and "nowhere/x" in result.output


def test_the_registered_mapping_can_live_in_another_folder_above_the_recordings(tmp_path: Path) -> None:
    write_target_recording(tmp_path / "capture", (3.0, 25.0))
    output = tmp_path / "registered.toml"  # one folder up from capture/
    result = CliRunner().invoke(main, ["register", str(tmp_path / "capture"), "-o", str(output)])
    assert result.exit_code == 0, result.output
    mapping = read_mapping(output)
    assert mapping.sessions[0].recording == "capture/target"
    assert mapping.body.prototype == "capture/prototype.ply"
