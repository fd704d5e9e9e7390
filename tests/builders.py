"""Small, fully-featured softprop datasets written through the real writer (shared by the tests)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.format import (
    Body,
    BodyPose,
    DatasetWriter,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    Registration,
    SessionInfo,
    SourceInfo,
    ViewCloud,
)

CAMERA_SIZE = (8, 6)  # width, height
DEPTH_SIZE = (16, 12)


def rigid(angle: float = 0.3, translation: tuple[float, float, float] = (1.0, 2.0, 3.0)) -> np.ndarray:
    matrix = np.eye(4)
    cosine, sine = np.cos(angle), np.sin(angle)
    matrix[:3, :3] = [[cosine, -sine, 0.0], [sine, cosine, 0.0], [0.0, 0.0, 1.0]]
    matrix[:3, 3] = translation
    return matrix


def intrinsics(width: int, height: int) -> np.ndarray:
    return np.array([[width, 0.0, width / 2], [0.0, width, height / 2], [0.0, 0.0, 1.0]])


def header(seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    prototype = rng.normal(size=(50, 3))
    prototype = (10.0 * prototype / np.linalg.norm(prototype, axis=1, keepdims=True)).astype(np.float32)
    cameras = [
        InternalCamera(name, intrinsics(*CAMERA_SIZE), CAMERA_SIZE, rigid(0.1 * index), np.zeros(5))
        for index, name in enumerate(["cam0", "cam1"])
    ]
    views = [
        ExternalView(
            "kinect0",
            intrinsics(*DEPTH_SIZE),
            DEPTH_SIZE,
            rigid(0.0, (0.0, 0.0, -500.0)),
            1.0,
            registration=Registration("icp", fitness=0.9, rmse_mm=1.5),
        ),
        ExternalView("kinect1", intrinsics(*DEPTH_SIZE), DEPTH_SIZE, rigid(1.0, (400.0, 0.0, -300.0)), 0.5),
    ]
    return {
        "body": Body("test-ball", 20.0, prototype, rest_shape=prototype.copy()),
        "cameras": cameras,
        "views": views,
        "normalization": Normalization(np.zeros(3), 12.0),
        "source": SourceInfo("other", "ab" * 32, name="unit-test"),
    }


def make_frames(session_index: int, count: int, *, with_pose: bool, seed: int = 0) -> list[Frame]:
    rng = np.random.default_rng(seed + 100 * session_index)
    frames = []
    width, height = CAMERA_SIZE
    depth_width, depth_height = DEPTH_SIZE
    for index in range(count):
        images = {name: rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for name in ("cam0", "cam1")}
        points = rng.normal(scale=10.0, size=(20 + index, 3)).astype(np.float32)
        clouds = {
            "kinect0": ViewCloud(
                points,
                colors=rng.integers(0, 256, points.shape, dtype=np.uint8),
                visibility=rng.random((depth_height, depth_width)) > 0.5,
            )
        }
        if index % 2 == 1:  # the second Kinect alternates with the first, as interfering Kinects do
            clouds["kinect1"] = ViewCloud(rng.normal(scale=10.0, size=(15, 3)).astype(np.float32))
        pose = None
        if with_pose:
            pose = BodyPose(rigid(0.05 * index), "tag", valid=index != 2, reprojection_error_px=0.5, tags_seen=(0, 3))
        frames.append(
            Frame(
                time_ns=1_000_000_000 * (session_index + 1) + 33_000_000 * index,
                images=images,
                clouds=clouds,
                pose=pose,
            )
        )
    return frames


SESSIONS = [
    SessionInfo("s01", "free", operator="alice", date="2026-01-02", notes="first", metadata={"hands": 0}),
    SessionInfo("s02", "compliant", operator="bob", date="2026-01-03", metadata={"hands": [1, 2]}),
]


def write_dataset(
    path: Path, *, image_encoding: str = "raw", frames_per_session: tuple[int, ...] = (4, 3), overwrite: bool = False
) -> dict[str, Any]:
    """Write a two-session dataset; return what was given, for comparisons."""
    given = header()
    frames = {}
    with DatasetWriter(path, image_encoding=image_encoding, overwrite=overwrite, **given) as writer:  # type: ignore[arg-type]
        for index, (info, count) in enumerate(zip(SESSIONS, frames_per_session, strict=True)):
            frames[info.id] = make_frames(index, count, with_pose=index == 0)
            writer.write_session(info, frames[info.id])
    given["frames"] = frames
    given["sessions"] = SESSIONS
    return given


IDENTITY_TOML = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"


def rgbd_scene_mapping(sessions: dict[str, str]) -> str:
    """The mapping of one RGB-D camera (Open3D's raw layout) seeing a static scene; ``sessions``: id -> recording."""
    session_tables = "".join(
        f'[sessions.{session}]\nrecording = "{recording}"\ndeformation = "free"\n'
        for session, recording in sessions.items()
    )
    return f"""mapping_version = "1.0.0"
[source]
kind = "raw"
sha256 = "{"0" * 64}"
[sync]
reference = "camera/color"
tolerance_ms = 5.0
[body]
name = "scene"
size_mm = 1000.0
prototype = "prototype.ply"
[body.normalization]
center = [0.0, 0.0, 1500.0]
scale = 1500.0
[body.pose]
source = "static"
T_world_body = {IDENTITY_TOML}
[cameras.rgb]
image = "camera/color"
camera_info = "camera/camera_info"
T_body_camera = {IDENTITY_TOML}
[views.depth]
depth = "camera/depth"
color = "camera/color"
camera_info = "camera/camera_info"
T_world_view = {IDENTITY_TOML}
[views.depth.registration]
method = "identity"
{session_tables}"""


def strip_view_masks(path: Path, view: str = "kinect0") -> None:
    """Delete every session's stored mask of ``view`` (pixel classes and 1.0 visibility), in place."""
    import h5py

    with h5py.File(path, "r+") as file:
        for session in file["sessions"]:
            group = file[f"sessions/{session}/clouds/{view}"]
            for name in ("visibility", "pixel_class"):
                if name in group:
                    del group[name]
