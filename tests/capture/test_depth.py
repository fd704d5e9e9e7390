"""Depth to points: back-projection through the intrinsics, against a brute-force pinhole model."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from softprop_data.capture.depth import depth_to_points


def test_back_projection_inverts_the_pinhole_projection() -> None:
    rng = np.random.default_rng(0)
    intrinsics = np.array([[525.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
    depth = rng.integers(400, 4000, size=(48, 64)).astype(np.uint16)
    depth[5, 7] = 0
    projection = depth_to_points(depth, 1.0, intrinsics)
    assert len(projection.points) == depth.size - 1
    projected = projection.points @ intrinsics.T
    np.testing.assert_allclose(projected[:, 0] / projected[:, 2], projection.columns, atol=1e-9)
    np.testing.assert_allclose(projected[:, 1] / projected[:, 2], projection.rows, atol=1e-9)
    np.testing.assert_allclose(projection.points[:, 2], depth[projection.rows, projection.columns])


def test_depth_units_scale_to_millimetres_and_invalid_returns_are_dropped() -> None:
    intrinsics = np.array([[100.0, 0.0, 1.0], [0.0, 100.0, 1.0], [0.0, 0.0, 1.0]])
    depth = np.array([[1.5, np.nan], [0.0, np.inf]], dtype=np.float32)
    projection = depth_to_points(depth, 1000.0, intrinsics)
    assert projection.points.tolist() == [[-15.0, -15.0, 1500.0]]


SHARED = Path(__file__).resolve().parents[3] / "shared" / "external" / "open3d_rgbd"


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/external/open3d_rgbd is absent")
def test_primesense_depth_back_projects_to_the_cloud_open3d_makes() -> None:
    from softprop_data._open3d import open3d

    o3d = open3d()
    calibration = json.loads((SHARED / "camera_primesense.json").read_text())
    intrinsics = np.asarray(calibration["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T  # stored column-major
    depth = cv2.imread(str(SHARED / "depth" / "00000.png"), cv2.IMREAD_UNCHANGED)
    ours = depth_to_points(depth, 1.0, intrinsics).points
    camera = o3d.camera.PinholeCameraIntrinsic(
        calibration["width"],
        calibration["height"],
        intrinsics[0, 0],
        intrinsics[1, 1],
        intrinsics[0, 2],
        intrinsics[1, 2],
    )
    theirs = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(depth), camera, depth_scale=1.0, depth_trunc=1e9, project_valid_depth_only=True
    )
    reference = np.asarray(theirs.points)
    assert ours.shape == reference.shape
    np.testing.assert_allclose(ours, reference, atol=1e-3)  # open3d computes in float32
