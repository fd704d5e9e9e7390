"""Depth to points: back-projection through the intrinsics, against a brute-force pinhole model."""

from __future__ import annotations

import numpy as np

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
