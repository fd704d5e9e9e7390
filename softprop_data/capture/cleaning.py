"""Cleaning an outside depth view: chroma key, crop, statistical outliers, down-sampling.

``clean_view`` runs the steps in this order on one depth frame (with its registered colour image):

1. back-projection of every valid depth pixel (``depth_to_points``);
2. the crop (``CleaningOptions.range_mm`` on the camera z, ``box_mm`` in the body frame);
3. the chroma key: pixels of the curtain or of a glove are not the body;
4. statistical outlier removal (flying pixels at silhouette edges, speckle);
5. down-sampling to at most ``target_points``, so every frame has a bounded size.

Chroma key defaults (OpenCV HSV: H 0..179, S and V 0..255), chosen for the simulator's colours:

- background, the green curtain RGB (40, 165, 70) = HSV (67, 193, 165): H 35..85, S >= 80, V >= 40;
- glove, the blue glove RGB (60, 55, 190) = HSV (121, 181, 190), shaded to V 85: H 100..135,
  S >= 80, V >= 30.

The saturation floors keep white, grey and pale bodies (the toy, the finger's bluish white at
S 11, the tags) whatever their hue. For a real curtain: photograph it under the rig's lights
without the body, convert to HSV and take the 1st and 99th percentiles of H, S and V over the
curtain (widen H by a few units, lower S and V for its shadows and folds); do the same for the
gloves. Keep the ranges clear of the body's own colours (check ``keep_mask`` on a frame). A hue
range with low > high wraps through 0 (reds).

Outliers: k = 20 neighbours, std ratio 2.0. Down-sampling: 4096 points, uniformly at random
(seeded); ``voxel`` gives a spatially even cloud instead, at the cost of a bisection per frame.

Pixel classes (format 1.1, :class:`~softprop_data.records.dataset.PixelClass`), for a view cleaned
with its registered colour image (RGB-D), from the chroma key and the depth (``pixel_classes``):

- BODY: the pixel's point survived the cleaning into the cloud (before down-sampling: every pixel
  of ``CleanedView.visibility``);
- BACKGROUND: no return; or a pixel the chroma key calls background (the curtain); or a return
  behind the body's farthest surface in this frame (camera z beyond the farthest body point's);
- OCCLUDER: any other return: in front of (or beside) the body and not the body, such as hands,
  forearms, tools, and what the crop or the outlier removal took out there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt
from pykdtree.kdtree import KDTree

from softprop_data.capture.depth import check_depth_size, depth_to_points
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import PixelClass

if TYPE_CHECKING:
    from softprop_data.capture.knn_kernel import NeighbourGrid

__all__ = [
    "ChromaKey",
    "CleanedView",
    "CleaningOptions",
    "HsvRange",
    "ImagePixels",
    "clean_view",
    "crop_mask",
    "downsample",
    "jump_edge_mask",
    "outlier_mask",
    "pixel_classes",
]

_COMPILED_EDGES = 4096  # pixels from which jump_edge_mask runs its compiled loop (the same mask either way)
_QUERY_ENTRIES = 1 << 21  # neighbour distances per KD-tree query block (16 MiB of float64)

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.floating[Any]]
Indices = npt.NDArray[np.intp]


@dataclass(frozen=True)
class HsvRange:
    """An inclusive OpenCV HSV box (H 0..179, S and V 0..255); ``low[0] > high[0]`` wraps the hue through 0."""

    low: tuple[int, int, int]
    high: tuple[int, int, int]

    def mask(self, hsv: npt.NDArray[np.uint8]) -> BoolArray:
        (h0, s0, v0), (h1, s1, v1) = self.low, self.high
        if h0 <= h1:
            return np.asarray(cv2.inRange(hsv, np.array([h0, s0, v0]), np.array([h1, s1, v1])) > 0)
        upper = cv2.inRange(hsv, np.array([h0, s0, v0]), np.array([179, s1, v1]))
        lower = cv2.inRange(hsv, np.array([0, s0, v0]), np.array([h1, s1, v1]))
        return np.logical_or(upper > 0, lower > 0)


CURTAIN = HsvRange((35, 80, 40), (85, 255, 255))
GLOVE = HsvRange((100, 80, 30), (135, 255, 255))


def _any_of(ranges: tuple[HsvRange, ...], color_rgb: npt.NDArray[np.uint8]) -> BoolArray:
    hsv = np.asarray(cv2.cvtColor(np.ascontiguousarray(color_rgb, dtype=np.uint8), cv2.COLOR_RGB2HSV), dtype=np.uint8)
    mask = np.zeros(hsv.shape[:2], dtype=bool)
    for hsv_range in ranges:
        mask |= hsv_range.mask(hsv)
    return mask


@dataclass(frozen=True)
class ChromaKey:
    """Colour ranges that are not the body: the background (curtain) and the occluders (gloves)."""

    background: tuple[HsvRange, ...] = (CURTAIN,)
    gloves: tuple[HsvRange, ...] = (GLOVE,)

    def occluder_mask(self, color_rgb: npt.NDArray[np.uint8]) -> BoolArray:
        """(H, W) True on glove pixels."""
        return _any_of(self.gloves, color_rgb)

    def background_mask(self, color_rgb: npt.NDArray[np.uint8]) -> BoolArray:
        """(H, W) True on background (curtain) pixels."""
        return _any_of(self.background, color_rgb)

    def keep_mask(self, color_rgb: npt.NDArray[np.uint8]) -> BoolArray:
        """(H, W) True on pixels that are neither background nor glove."""
        return ~_any_of(self.background + self.gloves, color_rgb)


def crop_mask(
    points: FloatArray,
    *,
    range_mm: tuple[float, float] | None = None,
    box_mm: npt.ArrayLike | None = None,
    T_box_points: FloatArray | None = None,
) -> BoolArray:
    """(N,) True on points inside the crop: camera z within ``range_mm`` (inclusive) and inside the box.

    ``points`` are in the camera frame; ``box_mm`` is (2, 3), its min and max corners, in the frame
    that ``T_box_points`` (4x4, default identity) takes the points into (the body frame).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.ones(len(points), dtype=bool)
    if range_mm is not None:
        inside &= (points[:, 2] >= range_mm[0]) & (points[:, 2] <= range_mm[1])
    if box_mm is not None:
        box = np.asarray(box_mm, dtype=np.float64).reshape(2, 3)
        moved = points if T_box_points is None else points @ T_box_points[:3, :3].T + T_box_points[:3, 3]
        inside &= np.all((moved >= box[0]) & (moved <= box[1]), axis=1)
    return inside


def jump_edge_mask(
    camera_z: FloatArray, jump_mm: float, relative: float = 0.0, pixels: npt.NDArray[np.integer[Any]] | None = None
) -> BoolArray:
    """(H, W) True on returns lying more than max(``jump_mm``, ``relative`` * z) behind one of their 8 neighbours;
    with ``pixels`` (flat indices), the mask at those pixels only (the same values).

    ``camera_z`` (H, W) mm, 0 or not finite where there is no return. Such a return is a mixed
    ("flying") pixel, on its way from a near surface to a far one, or the far surface's first
    pixel beside a near one: both are dropped, the near surface's own edge is kept. Points of a
    surface seen obliquely differ from their neighbours by far less than the threshold.
    """
    z = np.asarray(camera_z, dtype=np.float64)
    if z.ndim == 2 and z.size >= _COMPILED_EDGES:
        from softprop_data.capture.edge_kernel import jump_edges  # numba: imported on first use

        where = np.arange(z.size) if pixels is None else np.asarray(pixels).reshape(-1)
        found = jump_edges(np.ascontiguousarray(z), where.astype(np.int64), float(jump_mm), float(relative))
        return np.asarray(found.reshape(z.shape) if pixels is None else found)
    if pixels is not None:
        return jump_edge_mask(z, jump_mm, relative).reshape(-1)[np.asarray(pixels).reshape(-1)]
    returns = np.isfinite(z) & (z > 0)
    near = np.where(returns, z, np.inf)
    padded = np.pad(near, 1, mode="constant", constant_values=np.inf)
    height, width = z.shape
    nearest = np.full(z.shape, np.inf)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                nearest = np.minimum(nearest, padded[1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width])
    return np.asarray(returns & (z - nearest > np.maximum(jump_mm, relative * z)))


def _neighbour_grid(points: FloatArray, k1: int) -> NeighbourGrid | None:
    """The compiled grid search (the k-d tree's distances, bit for bit, in a fraction of its time), or None where
    the k-d tree must do it: non-finite points, or a crowded cloud whose grid would be quadratic."""
    if not np.isfinite(points).all():
        return None
    from softprop_data.capture.knn_kernel import NeighbourGrid  # numba: imported on first use

    grid = NeighbourGrid(np.asarray(points, dtype=np.float64), k1)
    return None if grid.crowded else grid


class ImagePixels(NamedTuple):
    """Where each point of a cloud comes from (:func:`outlier_mask`): its pixel (``columns``, ``rows``) of an image
    of ``shape`` (H, W), the point being the back-projection z * ((column - cx) / fx, (row - cy) / fy, 1) of its
    depth z > 0 with ``camera`` (fx, cx, fy, cy); one point per pixel."""

    columns: npt.NDArray[np.integer[Any]]
    rows: npt.NDArray[np.integer[Any]]
    shape: tuple[int, int]
    camera: tuple[float, float, float, float]


def outlier_mask(
    points: FloatArray, neighbours: int = 20, std_ratio: float = 2.0, pixels: ImagePixels | None = None
) -> BoolArray:
    """(N,) True on statistical outliers: mean distance to the k nearest others above mean + std_ratio * std.

    Mean and (sample) standard deviation are over the whole cloud. The point itself is not one of
    its neighbours: open3d's ``remove_statistical_outlier(nb_neighbors=k + 1, std_ratio)`` keeps the
    same points, apart from exact duplicates (which it always drops). ``pixels``: the cloud is a depth image's
    back-projection, whose nearest neighbours are searched among the points of nearby pixels first
    (``pixel_knn_kernel.pixel_neighbours``): the same distances, so the same mask.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    k = min(neighbours, len(points) - 1)
    if k < 1 or len(points) < 3:
        return np.zeros(len(points), dtype=bool)
    rows = max(1, _QUERY_ENTRIES // (k + 1))
    mean = np.empty(len(points), dtype=np.float64)
    squared = None
    if pixels is not None and np.isfinite(points).all():
        from softprop_data.capture.pixel_knn_kernel import pixel_neighbours  # numba: imported on first use

        squared = pixel_neighbours(points, pixels.columns, pixels.rows, pixels.shape, pixels.camera, k + 1)
    if squared is not None:
        for start in range(0, len(points), rows):
            distances = np.sqrt(squared[start : start + rows])
            mean[start : start + rows] = distances[:, 1:].mean(axis=1)
        threshold = mean.mean() + std_ratio * mean.std(ddof=1)
        return np.asarray(mean > threshold)
    grid = _neighbour_grid(points, k + 1)
    if grid is not None:
        for start in range(0, len(points), rows):  # in blocks: bounded memory, and Ctrl-C is seen between them
            distances = np.sqrt(grid.query(start, min(start + rows, len(points))))
            mean[start : start + rows] = distances[:, 1:].mean(axis=1)
    else:
        tree = KDTree(points)
        for start in range(0, len(points), rows):
            distances, _ = tree.query(points[start : start + rows], k=k + 1)
            mean[start : start + rows] = np.asarray(distances, dtype=np.float64)[:, 1:].mean(axis=1)
    threshold = mean.mean() + std_ratio * mean.std(ddof=1)
    return np.asarray(mean > threshold)


def _voxel_keys(points: FloatArray, low: FloatArray, size: float) -> npt.NDArray[np.int64]:
    cells = np.floor((points - low) / size).astype(np.int64)
    extent = cells.max(axis=0) + 1
    return np.asarray((cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2])


def _voxel_size(points: FloatArray, target: int) -> float:
    """The smallest voxel size found by bisection (in log scale) that leaves at most ``target`` voxels."""
    low, high = points.min(axis=0), points.max(axis=0)
    fits = float(np.max(high - low)) * 1.01 + 1e-9  # one voxel holds everything
    too_small = fits * 1e-4
    for _ in range(40):
        if fits / too_small < 1.0005:
            break
        middle = float(np.sqrt(fits * too_small))
        count = len(np.unique(_voxel_keys(points, low, middle)))
        if count <= target:
            fits = middle
            if count == target:
                break
        else:
            too_small = middle
    return fits


def _voxel_representatives(points: FloatArray, size: float) -> Indices:
    """Per voxel, the index of the point nearest the voxel's centroid."""
    _, voxel, counts = np.unique(_voxel_keys(points, points.min(axis=0), size), return_inverse=True, return_counts=True)
    voxel = voxel.reshape(-1)
    sums = np.stack([np.bincount(voxel, weights=points[:, axis]) for axis in range(3)], axis=1)
    centroids = sums.astype(np.float64) / counts[:, None]
    distance = np.linalg.norm(points - centroids[voxel], axis=1)
    order = np.lexsort((distance, voxel))
    first = np.ones(len(order), dtype=bool)
    first[1:] = voxel[order[1:]] != voxel[order[:-1]]
    return np.sort(order[first]).astype(np.intp)


def downsample(
    points: FloatArray, target: int, method: Literal["random", "voxel"] = "random", seed: int = 0
) -> Indices:
    """Sorted indices of at most ``target`` points; all of them when there are no more than that.

    ``random``: uniform without replacement, seeded. ``voxel``: a voxel grid whose size is bisected so
    that at most ``target`` voxels are occupied, one point per voxel (the nearest its centroid).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) <= target:
        return np.arange(len(points), dtype=np.intp)
    if target <= 0:
        return np.zeros(0, dtype=np.intp)
    if method == "random":
        chosen = np.random.default_rng(seed).choice(len(points), size=target, replace=False)
        return np.sort(chosen).astype(np.intp)
    return _voxel_representatives(points, _voxel_size(points, target))


@dataclass(frozen=True)
class CleaningOptions:
    """What ``clean_view`` does; every step but the chroma key and the bound can be switched off.

    ``chroma`` None keeps every colour (or there is no colour image). ``range_mm`` (near, far) is
    on the camera z, ``box_mm`` ((min x, y, z), (max x, y, z)) in the body frame; None = no crop.
    ``outlier_neighbours`` 0 skips outlier removal. ``target_points`` None keeps every point.
    """

    chroma: ChromaKey | None = field(default_factory=ChromaKey)
    range_mm: tuple[float, float] | None = None
    box_mm: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    outlier_neighbours: int = 20
    outlier_std_ratio: float = 2.0
    target_points: int | None = 4096
    downsample: Literal["random", "voxel"] = "random"
    seed: int = 0


@dataclass(frozen=True)
class CleanedView:
    """One cleaned view. ``visibility`` is every pixel kept as body, before down-sampling.

    ``pixel_class`` (H, W) uint8 is each pixel's :class:`PixelClass` (see the module docstring),
    given where the view came with its colour image (RGB-D); None otherwise.
    """

    points_body: npt.NDArray[np.float32]  # (N, 3) mm in the body frame
    rows: Indices  # (N,) pixel row of each point
    columns: Indices  # (N,) pixel column
    colors: npt.NDArray[np.uint8] | None  # (N, 3) RGB, when a colour image was given
    visibility: BoolArray  # (H, W)
    occluders: BoolArray  # (H, W) glove pixels (all False without colour or chroma key)
    pixel_class: npt.NDArray[np.uint8] | None = None  # (H, W) PixelClass, with a colour image


def _check_sizes(
    depth: npt.NDArray[Any], color_rgb: npt.NDArray[np.uint8] | None, width: int, height: int, where: str
) -> None:
    check_depth_size(depth, width, height, where)
    if color_rgb is not None and color_rgb.shape[:2] != depth.shape:
        raise ConversionError(
            f"{where}: the colour image is {color_rgb.shape[1]}x{color_rgb.shape[0]}, its depth {width}x{height}; "
            "use a colour stream registered to the depth (same size)"
        )


def pixel_classes(camera_z: FloatArray, body: BoolArray, background: BoolArray | None = None) -> npt.NDArray[np.uint8]:
    """(H, W) uint8 :class:`PixelClass` of every pixel of one depth frame.

    ``camera_z`` (H, W) is each pixel's return in mm along the camera's z (0 or not finite: no
    return); ``body`` (H, W) marks the pixels whose point survived cleaning into the cloud;
    ``background`` (H, W) the pixels the chroma key calls background (the curtain), if any. BODY
    where ``body``; BACKGROUND where there is no return, where ``background``, or where the return
    lies behind the farthest body pixel's (every return when no pixel is body: nothing to be in
    front of); OCCLUDER for every other return.
    """
    z = np.asarray(camera_z, dtype=np.float64)
    returns = np.isfinite(z) & (z > 0)
    body = np.asarray(body, dtype=bool) & returns
    farthest = float(z[body].max()) if body.any() else -np.inf
    occluder = returns & ~body & (z <= farthest)
    if background is not None:
        occluder &= ~np.asarray(background, dtype=bool)
    classes = np.full(z.shape, PixelClass.BACKGROUND, dtype=np.uint8)
    classes[occluder] = PixelClass.OCCLUDER
    classes[body] = PixelClass.BODY
    return classes


def clean_view(
    depth: npt.NDArray[Any],
    depth_scale_mm: float,
    intrinsics: FloatArray,
    color_rgb: npt.NDArray[np.uint8] | None,
    options: CleaningOptions,
    T_body_view: FloatArray,
    *,
    width: int,
    height: int,
    where: str,
) -> CleanedView:
    """The body's points in one depth frame, cleaned (see the module docstring for the steps), and
    with a colour image the pixel classes of the frame.

    ``width`` and ``height`` are the intrinsics' image size; ``where`` names the view and frame in
    errors (e.g. ``"view kinect0 in frame 17"``).
    """
    depth = np.asarray(depth)
    _check_sizes(depth, color_rgb, width, height, where)
    points, rows, columns = depth_to_points(depth, depth_scale_mm, intrinsics)
    kept = crop_mask(points, range_mm=options.range_mm, box_mm=options.box_mm, T_box_points=T_body_view)
    if len(points) and not kept.any():
        raise ConversionError(f"{where}: the crop removes every point; widen range_mm or box_mm in the mapping")
    occluders = np.zeros(depth.shape, dtype=bool)
    background = None
    if color_rgb is not None and options.chroma is not None:
        occluders = options.chroma.occluder_mask(color_rgb)
        background = options.chroma.background_mask(color_rgb)
        kept &= ~(occluders | background)[rows, columns]
    camera_z = np.zeros(depth.shape, dtype=np.float64)
    camera_z[rows, columns] = points[:, 2]
    points, rows, columns = points[kept], rows[kept], columns[kept]
    if options.outlier_neighbours > 0:
        inliers = ~outlier_mask(points, options.outlier_neighbours, options.outlier_std_ratio)
        points, rows, columns = points[inliers], rows[inliers], columns[inliers]
    visibility = np.zeros(depth.shape, dtype=bool)
    visibility[rows, columns] = True
    classes = None if color_rgb is None else pixel_classes(camera_z, visibility, background)
    if options.target_points is not None:
        chosen = downsample(points, options.target_points, options.downsample, options.seed)
        points, rows, columns = points[chosen], rows[chosen], columns[chosen]
    points_body = points @ T_body_view[:3, :3].T + T_body_view[:3, 3]
    return CleanedView(
        points_body=points_body.astype(np.float32),
        rows=rows,
        columns=columns,
        colors=None if color_rgb is None else np.asarray(color_rgb[rows, columns], dtype=np.uint8),
        visibility=visibility,
        occluders=occluders,
        pixel_class=classes,
    )
