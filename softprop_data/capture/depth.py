"""Depth images to point clouds: back-projection through the pinhole intrinsics."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from softprop_data.errors import ConversionError

__all__ = ["BackProjection", "check_depth_size", "depth_to_points"]


class BackProjection(NamedTuple):
    points: npt.NDArray[np.float64]  # (N, 3) mm in the depth camera's frame (z forward)
    rows: npt.NDArray[np.intp]  # (N,) pixel row of each point, for reprojection and colour lookup
    columns: npt.NDArray[np.intp]  # (N,) pixel column


def depth_to_points(
    depth: npt.NDArray[Any], depth_scale_mm: float, intrinsics: npt.NDArray[np.floating[Any]]
) -> BackProjection:
    """Every pixel with a valid return (finite, > 0) as a 3D point: z = depth * scale, x = (u - cx) z / fx.

    Pixel centres are at integer coordinates, as in OpenCV and ROS CameraInfo.
    """
    z = np.asarray(depth, dtype=np.float64) * float(depth_scale_mm)
    rows, columns = np.nonzero(np.isfinite(z) & (z > 0))
    z = z[rows, columns]
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    points = np.column_stack([(columns - cx) * z / fx, (rows - cy) * z / fy, z])
    return BackProjection(points, rows, columns)


def check_depth_size(depth: npt.NDArray[Any], width: int, height: int, where: str) -> None:
    """Refuse a depth image whose size is not the one its intrinsics describe."""
    if depth.ndim != 2 or depth.shape != (height, width):
        size = f"{depth.shape[1]}x{depth.shape[0]}" if depth.ndim == 2 else f"of shape {depth.shape}"
        raise ConversionError(
            f"{where}: the depth image is {size} but its intrinsics are for {width}x{height}; "
            "give the camera info that belongs to this depth stream"
        )
