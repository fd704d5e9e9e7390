"""Which points a view could have seen: a depth test against the view's pixel classes and the cloud itself.

A point ``x`` (mm, body frame) is *visible* in a view when, with ``[X, Y, Z] = T_view_body @ [x, 1]``:

1. ``Z > 0`` (in front of the camera), and its pinhole projection ``[u, v, 1] ~ K @ [X, Y, Z]``
   (pixel centres at integer coordinates, rounded to the nearest pixel, halves up) lies in the image;
2. its pixel is not ``OCCLUDER`` or ``UNKNOWN`` (``BACKGROUND`` keeps it visible: a prediction that
   overshoots the silhouette is charged);
3. the cloud does not hide it: with the splat radius ``r = radius_factor * s`` (``s`` the 90th percentile
   of the cloud's nearest-neighbour spacing, from a fixed sample of ``SPACING_SAMPLE`` points queried
   k = 2 on its own tree), every point is splatted into a z-buffer at its depth over a square of
   ``2R + 1`` pixels, ``R = ceil(f * r / median Z)`` (``f`` the mean focal length); the point is hidden
   when ``Z > zbuffer[v, u] + tol(Z)``, ``tol(Z) = w(Z) + 3 sigma(Z)``, ``w(Z) = max(r, R Z / f)`` the
   splat's reach in mm at that depth (pixels are coarse next to a dense cloud's spacing),
   ``sigma(Z) = 0.6 mm + 1.4e-6 Z² / mm`` (the simulator's Kinect noise;
   the quadratic growth follows Khoshelham & Elberink 2012, Sensors 12(2):1437).

Why these values: points sampled at random leave gaps, and a back-side point that shows through one gap
becomes the frame's Hausdorff distance. With uniform samples the chance that a splat of radius ``k`` times
the median spacing covers nothing is ``2^(-k^2)``; the 90th percentile spacing is 1.8 times the median, so
``r = 2.5 s90`` (4.6 median spacings) leaves about one gap in 10^6 splats. Measured on simulated balloon
frames (2,000 to 40,000 truth samples): ``r = 1.5 x`` the median spacing let 14 to 23 back-side points
per frame through (mean Hausdorff 188 mm); ``2.5 s90`` let none through (4.8 mm, the noise floor). The
tolerance ``w + 3 sigma`` keeps a surface's own neighbours within the splat visible up to about 45 degrees
from the view, and hides anything a body's thickness behind. Steeper surfaces may count as hidden: their
predicted points are then not charged (GT -> prediction still is).

Cost: O(N) to project and test, plus a per-pixel minimum (``np.minimum.at``) and one separable minimum
filter of the splat's square over the cloud's bounding box in pixels.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from softprop_data.metrics.distances import KDTree
from softprop_data.metrics.errors import MetricError

__all__ = [
    "DEPTH_TOLERANCE",
    "RADIUS_FACTOR",
    "SPACING_SAMPLE",
    "depth_tolerance_mm",
    "kinect_sigma_mm",
    "neighbour_spacing",
    "pixel_classes",
    "visible_points",
]

RADIUS_FACTOR = 2.5
SPACING_PERCENTILE = 90.0
SPACING_SAMPLE = 256
SIGMA_BASE_MM = 0.6
SIGMA_QUADRATIC_PER_MM = 1.4e-6
DEPTH_TOLERANCE = (
    "w(z) + 3 * sigma(z), w(z) = max(r, R z / f) the splat's reach, sigma(z) = 0.6 mm + 1.4e-6 * z^2 / mm "
    "(Kinect noise, Khoshelham & Elberink 2012)"
)

_BODY, _OCCLUDER, _UNKNOWN = 1, 2, 3  # records.dataset.PixelClass, which this floor does not import


def kinect_sigma_mm(depth_mm: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The depth noise's standard deviation at ``depth_mm``: ``0.6 + 1.4e-6 z²`` mm."""
    return SIGMA_BASE_MM + SIGMA_QUADRATIC_PER_MM * depth_mm * depth_mm


def depth_tolerance_mm(
    depth_mm: npt.NDArray[np.float64], radius_mm: float | npt.NDArray[np.float64], sigma_scale: float = 3.0
) -> npt.NDArray[np.float64]:
    """How far behind the z-buffer a point may lie and still be visible: ``r + 3 sigma(z)``."""
    return radius_mm + sigma_scale * kinect_sigma_mm(depth_mm)


def neighbour_spacing(tree: KDTree, sample: int = SPACING_SAMPLE) -> float:
    """The 90th percentile of the distance from a point of the tree's cloud to its nearest other point.

    A high percentile, not the median, so that a clumpy cloud's gaps set the splat size.

    The sample is ``sample`` evenly spaced indices (deterministic); 0.0 for a single point.
    """
    cloud = tree.cloud
    if len(cloud) < 2:
        return 0.0
    picks = np.unique(np.linspace(0, len(cloud) - 1, min(sample, len(cloud))).astype(np.intp))
    distances = tree.distances(cloud[picks], k=2)
    return float(np.percentile(distances[:, 1], SPACING_PERCENTILE))


def _window_minimum(values: npt.NDArray[np.float64], length: int, axis: int) -> npt.NDArray[np.float64]:
    """``out[i] = min(values[i : i + length])`` along ``axis``, in O(log length) passes (exact)."""
    moved = np.moveaxis(values, axis, 0)
    found, span = moved, 1  # found[i] = min(moved[i : i + span])
    while 2 * span <= length:
        found = np.minimum(found[:-span], found[span:])
        span *= 2
    count = len(moved) - length + 1
    return np.moveaxis(np.minimum(found[:count], found[length - span : length - span + count]), 0, axis)


def _square_minimum(zbuffer: npt.NDArray[np.float64], half: int) -> npt.NDArray[np.float64]:
    """The minimum over the ``2 half + 1`` square around each pixel, +inf outside: what
    ``scipy.ndimage.minimum_filter(zbuffer, size=2 half + 1, mode="constant", cval=inf)`` gives, without
    importing scipy.ndimage (a second of start-up) on the scoring path."""
    padded = np.pad(zbuffer, half, mode="constant", constant_values=np.inf)
    return _window_minimum(_window_minimum(padded, 2 * half + 1, 0), 2 * half + 1, 1)


def pixel_classes(mask: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """A view's mask as pixel classes: uint8 classes as they are, a 1.0 bool mask as BODY / UNKNOWN."""
    array = np.asarray(mask)
    if array.ndim != 2:
        raise MetricError(f"a view's pixel classes must be (H, W), got {array.shape}")
    if array.dtype == np.bool_:
        classes: npt.NDArray[np.uint8] = np.where(array, np.uint8(_BODY), np.uint8(_UNKNOWN)).astype(np.uint8)
        return classes
    return np.asarray(array, dtype=np.uint8)


def visible_points(
    points_body: npt.NDArray[np.float64],
    T_view_body: npt.ArrayLike,
    intrinsics: npt.ArrayLike,
    pixel_class: npt.ArrayLike | None,
    spacing_mm: float,
    *,
    resolution: tuple[int, int] | None = None,
    radius_factor: float = RADIUS_FACTOR,
    sigma_scale: float = 3.0,
) -> npt.NDArray[np.bool_]:
    """Mask (N,) of the points of ``points_body`` the view could have seen (see the module doc).

    ``pixel_class``: the view's (H, W) classes (uint8 ``PixelClass`` values, or a 1.0 bool mask, BODY
    where true); None scores every pixel as background (frustum and self-occlusion only) and then needs
    ``resolution`` (width, height). ``spacing_mm``: the cloud's :func:`neighbour_spacing`.
    """
    pose, camera = np.asarray(T_view_body, np.float64), np.asarray(intrinsics, np.float64)
    classes = None if pixel_class is None else pixel_classes(pixel_class)
    if pose.shape != (4, 4) or camera.shape != (3, 3):
        raise MetricError(f"need a 4x4 pose and 3x3 intrinsics; got {pose.shape}, {camera.shape}")
    if classes is not None:
        height, width = classes.shape
    elif resolution is not None:
        width, height = resolution
    else:
        raise MetricError("give the view's pixel classes or its resolution")
    view = points_body @ pose[:3, :3].T + pose[:3, 3]
    depth = view[:, 2]
    visible: npt.NDArray[np.bool_] = np.asarray(depth > 0.0, dtype=np.bool_)
    front = np.flatnonzero(visible)
    pixels = view[front] @ camera.T
    u = np.floor(pixels[:, 0] / pixels[:, 2] + 0.5)
    v = np.floor(pixels[:, 1] / pixels[:, 2] + 0.5)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    visible[front[~inside]] = False
    front = front[inside]
    if front.size == 0:
        return visible
    ui, vi, z = u[inside].astype(np.intp), v[inside].astype(np.intp), depth[front]
    if classes is not None:
        seen = classes[vi, ui]
        blocked = (seen == _OCCLUDER) | (seen == _UNKNOWN)
        visible[front[blocked]] = False
    radius_mm = radius_factor * spacing_mm
    focal = 0.5 * (abs(camera[0, 0]) + abs(camera[1, 1]))
    splat = int(np.ceil(focal * radius_mm / float(np.median(z))))
    u0, v0 = max(int(ui.min()) - splat, 0), max(int(vi.min()) - splat, 0)
    u1, v1 = min(int(ui.max()) + splat + 1, width), min(int(vi.max()) + splat + 1, height)
    zbuffer = np.full((v1 - v0, u1 - u0), np.inf)
    np.minimum.at(zbuffer.reshape(-1), (vi - v0) * (u1 - u0) + (ui - u0), z)  # flat indices: numpy's fast path
    if splat > 0:
        zbuffer = _square_minimum(zbuffer, splat)
    hidden = z > zbuffer[vi - v0, ui - u0] + depth_tolerance_mm(z, radius_mm, sigma_scale)
    visible[front[hidden]] = False
    return visible
