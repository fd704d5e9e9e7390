"""A tiny rig and two sessions of synthetic messages, for the exporter tests (no simulator needed).

Every stream runs on its own clock (odd offsets, jitter), so a test that finds the stamps back
knows they were kept to the nanosecond. ``messages()`` is deterministic: calling it again yields
the same content, which the tests use as the expected values.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator

import cv2
import numpy as np
from builders import intrinsics, rigid

from softprop_data.records.dataset import ExternalView, InternalCamera, Normalization, Registration, SessionInfo
from softprop_data.records.messages import (
    CameraInfo,
    CameraInfoMessage,
    CaptureHeader,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamSpec,
)
from softprop_data.simulate.recording import RigDescription, SessionRecording, TagLayout

CAMERA_SIZE = (8, 6)  # width, height
DEPTH_SIZE = (10, 7)
SHA = "5e" * 32
T_WORLD_KINECT = rigid(0.7, (412.5, -30.25, 1234.0))

STREAMS = (
    StreamSpec("cam0/image", "image", "cam0", 30.0, "internal:cam0"),
    StreamSpec("cam0/camera_info", "camera_info", "cam0", 0.0, "internal:cam0"),
    StreamSpec("cam1/image", "image", "cam1", 30.0, "internal:cam1"),
    StreamSpec("cam1/camera_info", "camera_info", "cam1", 0.0, "internal:cam1"),
    StreamSpec("kinect0/depth", "depth", "kinect0", 15.0, "external:kinect0"),
    StreamSpec("kinect0/color", "color", "kinect0", 15.0, "external:kinect0"),
    StreamSpec("kinect0/camera_info", "camera_info", "kinect0", 0.0, "external:kinect0"),
    StreamSpec("kinect0/points", "cloud", "kinect0", 15.0, "external:kinect0"),
    StreamSpec("tf/kinect0", "pose", "kinect0", 0.0, "extrinsics:kinect0"),
    StreamSpec("body/pose", "pose", "body", 30.0, "body_pose"),
)


def rig(*, pose_source: str = "static") -> RigDescription:
    rng = np.random.default_rng(7)
    prototype = rng.normal(size=(40, 3)).astype(np.float32) * np.float32(11.3)
    width, height = CAMERA_SIZE
    cameras = tuple(
        InternalCamera(name, intrinsics(width, height), CAMERA_SIZE, rigid(0.2 * index, (0.5, -1.25, 3.0 + index)))
        for index, name in enumerate(("cam0", "cam1"))
    )
    views = (
        ExternalView(
            "kinect0",
            intrinsics(*DEPTH_SIZE),
            DEPTH_SIZE,
            T_WORLD_KINECT,
            1.0,
            registration=Registration("simulator", fitness=1.0, rmse_mm=0.0),
        ),
    )
    tags = None
    if pose_source == "tag":
        tags = TagLayout("tag36h11", 12.5, {3: rigid(0.1, (0.0, 0.0, 20.0)), 0: rigid(-0.4, (5.0, 0.0, 18.0))})
    return RigDescription(
        body_name="test-ball",
        body_size_mm=22.6,
        prototype=prototype,
        normalization=Normalization(np.array([0.25, -0.5, 1.0]), 13.75),
        cameras=cameras,
        views=views,
        pose_source=pose_source,  # type: ignore[arg-type]
        static_body_pose=rigid(0.05, (0.0, 0.0, 800.0)) if pose_source == "static" else None,
        tags=tags,
        rest_shape=prototype[:6].copy(),
        rest_faces=np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0]], dtype=np.int32),
        extra={"lighting": "lab", "tags": [1, 2]},
    )


def _messages(index: int, frames: int) -> Iterator[Message]:
    rng = np.random.default_rng(100 + index)
    width, height = CAMERA_SIZE
    depth_width, depth_height = DEPTH_SIZE
    start = 1_700_000_000_000_000_000 + 60_000_000_000 * index
    messages: list[Message] = [
        CameraInfoMessage("cam0/camera_info", start + 11, "cam0", CameraInfo(width, height, intrinsics(width, height))),
        CameraInfoMessage(
            "cam1/camera_info",
            start + 13,
            "cam1",
            CameraInfo(width, height, intrinsics(width, height), np.array([0.1, -0.02, 0.001, 0.0005, 0.003])),
        ),
        CameraInfoMessage(
            "kinect0/camera_info",
            start + 17,
            "kinect0",
            CameraInfo(depth_width, depth_height, intrinsics(*DEPTH_SIZE), np.zeros(5), "none"),
        ),
        PoseMessage("tf/kinect0", start + 19, "world", "kinect0", T_WORLD_KINECT),
    ]
    for frame in range(frames):
        internal = start + 1_000_003 + 33_333_333 * frame
        messages.append(
            ImageMessage("cam0/image", internal, "cam0", rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
        )
        pixels = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        encoded = cv2.imencode(".png", cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR))[1].tobytes()
        messages.append(
            ImageMessage("cam1/image", internal + 777 + int(rng.integers(0, 500)), "cam1", EncodedImage(encoded, "png"))
        )
        messages.append(PoseMessage("body/pose", internal + 5, "world", "body", rigid(0.01 * frame, (1.5, 2.0, 800.0))))
        if frame % 2 == 0:
            external = start + 7_654_321 + 66_666_667 * (frame // 2) + int(rng.integers(0, 1000))
            depth = rng.integers(0, 4000, (depth_height, depth_width)).astype(np.uint16)
            depth[0, 0] = 0
            depth[1, 2] = 65535
            messages.append(DepthMessage("kinect0/depth", external, "kinect0", depth, 1.0))
            messages.append(
                ImageMessage(
                    "kinect0/color",
                    external + 1,
                    "kinect0",
                    rng.integers(0, 256, (depth_height, depth_width, 3), dtype=np.uint8),
                )
            )
            points = rng.normal(scale=100.0, size=(9, 3)).astype(np.float32)
            colors = rng.integers(0, 256, (9, 3), dtype=np.uint8)
            messages.append(CloudMessage("kinect0/points", external + 2, "kinect0", points, colors))
    messages.sort(key=lambda message: message.time_ns)
    yield from messages


def session(index: int, frames: int = 3) -> SessionRecording:
    info = [
        SessionInfo("s01", "free", operator="alice", date="2026-01-02", notes="first", metadata={"hands": 0}),
        SessionInfo("s02", "compliant", operator="bob", date="2026-01-03", metadata={"hands": [1, 2]}),
    ][index]
    header = CaptureHeader(info.id, STREAMS, metadata={"rig": "unit-test", "index": index})
    return SessionRecording(info, header, lambda: _messages(index, frames))


def sessions() -> list[SessionRecording]:
    return [session(0), session(1, frames=4)]


def by_stream(recording: SessionRecording) -> dict[str, list[Message]]:
    """The session's messages grouped by stream, in order: what an export must give back."""
    grouped: dict[str, list[Message]] = defaultdict(list)
    for message in recording.messages():
        grouped[message.stream].append(message)
    return dict(grouped)


def decode_png(data: bytes) -> np.ndarray:
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def matrix_from(
    translation: tuple[float, float, float], quaternion_xyzw: tuple[float, float, float, float]
) -> np.ndarray:
    x, y, z, w = quaternion_xyzw
    matrix = np.eye(4)
    matrix[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    matrix[:3, 3] = translation
    return matrix
