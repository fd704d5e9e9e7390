"""Small rigid-geometry helpers: rotations, look-at camera poses, pinhole intrinsics."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["axis_angle", "intrinsics_from_fov", "look_at", "rigid", "rotate_about", "transform_points"]

FloatArray = npt.NDArray[np.floating[Any]]


def axis_angle(axis: FloatArray, angle: float) -> FloatArray:
    """The 3x3 rotation by ``angle`` radians about ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * skew + (1.0 - np.cos(angle)) * skew @ skew)


def rotate_about(points: FloatArray, axis: FloatArray, angles: FloatArray, centre: FloatArray) -> FloatArray:
    """Rotate each point about ``axis`` through ``centre`` by its own angle (vectorised Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    relative = points - centre
    cosine, sine = np.cos(angles)[:, None], np.sin(angles)[:, None]
    along = (relative @ axis)[:, None] * axis
    x, y, z = relative[:, 0], relative[:, 1], relative[:, 2]  # np.cross(axis, relative), its operations
    cross = np.stack([axis[1] * z - axis[2] * y, axis[2] * x - axis[0] * z, axis[0] * y - axis[1] * x], axis=1)
    rotated = relative * cosine + cross * sine + along * (1.0 - cosine)
    return np.asarray(rotated + centre)


def rigid(rotation: FloatArray, translation: FloatArray) -> FloatArray:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = translation
    return matrix


def look_at(eye: FloatArray, target: FloatArray, up: FloatArray | None = None) -> FloatArray:
    """T_parent_camera for an OpenCV camera (z forward, x right, y down) at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    if abs(float(forward @ up)) > 0.99:
        up = np.array([1.0, 0.0, 0.0]) if abs(forward[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return rigid(np.column_stack([right, down, forward]), eye)


def intrinsics_from_fov(width: int, height: int, horizontal_fov_deg: float) -> FloatArray:
    """Pinhole K with square pixels and the principal point at the image centre."""
    focal = (width / 2.0) / np.tan(np.radians(horizontal_fov_deg) / 2.0)
    return np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])


def transform_points(matrix: FloatArray, points: FloatArray) -> FloatArray:
    return np.asarray(points @ matrix[:3, :3].T + matrix[:3, 3])
