"""The tag plates' geometry and texture: tag36h11 quads on the body, box-filtered as a sensor integrates them."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.simulate.bodies import TagSpec
from softprop_data.simulate.geometry import transform_points
from softprop_data.simulate.meshes import TriangleMesh

__all__ = ["tag_colors", "tag_meshes"]

FloatArray = npt.NDArray[np.floating[Any]]


@functools.cache
def _tag_texture(tag_id: int) -> npt.NDArray[np.float64]:
    """The tag36h11 bitmap with a one-cell white margin: 10 x 10 cells, 1 = white."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, 8)
    return np.pad(marker.astype(np.float64) / 255.0, 1, constant_values=1.0)


@functools.cache
def _padded_texture(tag_id: int) -> npt.NDArray[np.float64]:
    """The texture with one more white cell all round: white beyond the margin (read only)."""
    texture = np.pad(_tag_texture(tag_id), 1, constant_values=1.0)
    texture.setflags(write=False)
    return texture


def tag_meshes(tags: TagSpec) -> tuple[TriangleMesh, list[int], list[FloatArray]]:
    """One quad per tag (with its white margin), in the body frame; ids and T_body_tag in quad order."""
    half = tags.size_mm * 10.0 / 8.0 / 2.0
    corners = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
    vertices, faces, ids, poses = [], [], [], []
    for index, (tag_id, body_tag) in enumerate(sorted(tags.poses.items())):
        vertices.append(transform_points(body_tag, corners))
        faces.append(np.array([[0, 1, 2], [0, 2, 3]]) + 4 * index)
        ids.append(tag_id)
        poses.append(body_tag)
    return TriangleMesh(np.concatenate(vertices), np.concatenate(faces).astype(np.int32)), ids, poses


def _box_weights(position: FloatArray, footprint: FloatArray) -> tuple[npt.NDArray[np.intp], FloatArray]:
    """The first cell a pixel's footprint [position - footprint/2, position + footprint/2] covers, and its share."""
    low = position - footprint / 2.0
    first = np.floor(low).astype(np.intp)
    share = np.clip((first + 1 - low) / footprint, 0.0, 1.0)
    return first, share


def tag_colors(
    points: FloatArray,
    quads: npt.NDArray[Any],
    footprint_mm: FloatArray,
    tags: TagSpec,
    ids: list[int],
    poses: list[FloatArray],
) -> FloatArray:
    """Tag texture, box-filtered over each pixel's footprint: edges are anti-aliased as a sensor would
    integrate them, so tag corners can be found to a fraction of a pixel."""
    shade = np.zeros(len(points))
    cell_mm = tags.size_mm / 8.0
    extent = tags.size_mm * 10.0 / 8.0
    for quad, (tag_id, body_tag) in enumerate(zip(ids, poses, strict=True)):
        selected = quads == quad
        if not np.any(selected):
            continue
        local = transform_points(np.linalg.inv(body_tag), points[selected])
        footprint = np.clip(footprint_mm[selected] / cell_mm, 1e-3, 0.999)
        column, column_share = _box_weights((local[:, 0] / extent + 0.5) * 10.0, footprint)
        row, row_share = _box_weights((0.5 - local[:, 1] / extent) * 10.0, footprint)
        texture = _padded_texture(tag_id)
        value = np.zeros(len(local))
        for dr, row_weight in ((0, row_share), (1, 1.0 - row_share)):
            for dc, column_weight in ((0, column_share), (1, 1.0 - column_share)):
                cells = texture[np.clip(row + dr + 1, 0, 11), np.clip(column + dc + 1, 0, 11)]
                value += row_weight * column_weight * cells
        shade[selected] = value
    return np.asarray(20.0 + 215.0 * shade[:, None] * np.ones(3))
