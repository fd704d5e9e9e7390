"""AprilTag markers in colour images, and the body pose from the tags of a known layout.

``detect_tags`` finds tags with OpenCV's aruco module. Its AprilTag quad finder
(``CORNER_REFINE_APRILTAG``, a port of the AprilTag library's) gives the most accurate
quads; the quads OpenCV's decoder rejects are decoded again here the AprilTag way (bilinear
samples at the cell centres, a threshold halfway between the black border and the white
margin, light sharpening), which rescues tags of only two or three pixels per cell.
``refine=True`` then aligns each tag's bitmap to the image (ECC, a homography), which uses
every cell edge and the grey levels of the edge pixels rather than the four outline edges.

Corners follow OpenCV: pixel centres at integer coordinates (the AprilTag quad finder puts
them at +0.5; that is undone here), ordered top-left, top-right, bottom-right, bottom-left of
the upright marker, whose axes are x right, y up, z out of the tag.

``estimate_body_pose`` solves one PnP over every corner of every layout tag seen.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from softprop_data.errors import ConversionError

__all__ = ["TagDetection", "TagPose", "detect_tags", "estimate_body_pose"]

FloatArray = npt.NDArray[np.float64]

_FAMILIES: dict[str, int] = {
    "tag16h5": cv2.aruco.DICT_APRILTAG_16h5,
    "tag25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "tag36h10": cv2.aruco.DICT_APRILTAG_36h10,
    "tag36h11": cv2.aruco.DICT_APRILTAG_36h11,
}
_APRILTAG_ORIGIN = 0.5
_MAX_BIT_ERRORS = 2  # the AprilTag library's default
_MIN_CONTRAST = 10.0  # grey levels between the black border and the white margin
_SHARPENING = 0.25  # the AprilTag library's decode_sharpening
_LAPLACIAN = np.array([[0.0, -1.0, 0.0], [-1.0, 4.0, -1.0], [0.0, -1.0, 0.0]])
_ECC_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)


@dataclass(frozen=True)
class TagDetection:
    """One tag in an image: its id and its corners (4, 2) px, top-left, top-right, bottom-right, bottom-left."""

    id: int
    corners: FloatArray


@dataclass(frozen=True)
class TagPose:
    """T_view_body (4x4, mm), the layout tags it rests on, and the RMS reprojection error over their corners."""

    T_view_body: FloatArray
    tags_seen: tuple[int, ...]
    reprojection_error_px: float


def _prefix(where: str) -> str:
    return f"{where}: " if where else ""


# -- detection ------------------------------------------------------------------------------


def _dictionary(family: str, where: str) -> Any:
    if family not in _FAMILIES:
        raise ConversionError(
            f"{_prefix(where)}unknown tag family {family!r}; set body.pose.family to one of {sorted(_FAMILIES)}"
        )
    return cv2.aruco.getPredefinedDictionary(_FAMILIES[family])


@functools.cache
def _detector(family: str) -> Any:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    parameters.perspectiveRemovePixelPerCell = 8  # the default 4 loses small tags
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(_FAMILIES[family]), parameters)


def _gray(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    if image.ndim == 2:
        return image
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY))


def _signed_area(quad: FloatArray) -> float:
    """Positive when the corners run clockwise on screen (x right, y down), as OpenCV orders them."""
    x, y = quad[:, 0], quad[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) / 2.0


def _marker_to_image(quad: FloatArray, cells: int) -> FloatArray:
    """The homography from marker units (the black square spans [0, cells]^2) to the image."""
    square = np.array([[0, 0], [cells, 0], [cells, cells], [0, cells]], dtype=np.float32)
    return np.asarray(cv2.getPerspectiveTransform(square, quad.astype(np.float32)), dtype=np.float64)


@functools.cache
def _cell_grid(cells: int) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Centres of the marker's cells plus a one-cell margin (marker units), and the margin and border rings."""
    side = cells + 2
    centres = np.arange(side, dtype=np.float64) - 0.5
    columns, rows = np.meshgrid(centres, centres)
    margin = np.ones((side, side), dtype=bool)
    margin[1:-1, 1:-1] = False
    border = np.zeros((side, side), dtype=bool)
    border[1:-1, 1:-1] = True
    border[2:-2, 2:-2] = False
    return np.column_stack([columns.ravel(), rows.ravel()]), margin, border


def _decode(gray: npt.NDArray[np.uint8], quad: FloatArray, dictionary: Any) -> TagDetection | None:
    """The tag a rejected quad holds, if its cells read as a code of ``dictionary`` within two bit errors."""
    if _signed_area(quad) < 0:
        quad = quad[::-1]
    bits = int(dictionary.markerSize)
    grid, margin, border = _cell_grid(bits + 2)
    points = cv2.perspectiveTransform(grid[None], _marker_to_image(quad, bits + 2))[0]
    samples = ndimage.map_coordinates(gray.astype(np.float64), [points[:, 1], points[:, 0]], order=1, mode="nearest")
    values = samples.reshape(bits + 4, bits + 4)
    black, white = float(values[border].mean()), float(values[margin].mean())
    if white - black < _MIN_CONTRAST:
        return None
    sharpened = values + _SHARPENING * ndimage.convolve(values, _LAPLACIAN, mode="nearest")
    marker = (sharpened > (black + white) / 2)[1:-1, 1:-1]
    if np.count_nonzero(marker[border[1:-1, 1:-1]]) > bits // 2:
        return None
    correctable = max(int(dictionary.maxCorrectionBits), 1)
    found, tag_id, rotation = dictionary.identify(
        marker[1:-1, 1:-1].astype(np.uint8), min(_MAX_BIT_ERRORS, correctable) / correctable
    )
    return TagDetection(int(tag_id), np.roll(quad, int(rotation), axis=0)) if found else None


def _is_duplicate(candidate: TagDetection, found: Sequence[TagDetection]) -> bool:
    centre = candidate.corners.mean(axis=0)
    edge = float(np.linalg.norm(candidate.corners[1] - candidate.corners[0]))
    return any(
        other.id == candidate.id and np.linalg.norm(other.corners.mean(axis=0) - centre) < edge / 2 for other in found
    )


@functools.lru_cache(maxsize=256)
def _template(family: str, tag_id: int, pixels_per_cell: int) -> npt.NDArray[np.float32]:
    """The tag's bitmap with a one-cell white margin, ``pixels_per_cell`` pixels a cell."""
    dictionary = cv2.aruco.getPredefinedDictionary(_FAMILIES[family])
    side = (int(dictionary.markerSize) + 2) * pixels_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, side)
    return np.pad(marker, pixels_per_cell, constant_values=255).astype(np.float32)


def _refine(gray: npt.NDArray[np.float32], detection: TagDetection, family: str, cells: int) -> TagDetection:
    """ECC-align the tag's bitmap to the image; the quad stays when ECC fails or moves a corner half a cell."""
    cell_px = float(np.mean(np.linalg.norm(detection.corners - np.roll(detection.corners, 1, axis=0), axis=1))) / cells
    per_cell = int(np.clip(np.ceil(2.0 * cell_px), 8, 24))
    template_to_marker = np.array([[1.0, 0.0, 0.5 - per_cell], [0.0, 1.0, 0.5 - per_cell], [0.0, 0.0, per_cell]])
    template_to_marker /= per_cell
    # ECC takes the gradients of its whole input image: give it the tag's neighbourhood only
    low = np.maximum(np.floor(detection.corners.min(axis=0) - 2 * cell_px), 0).astype(int)
    high = np.minimum(np.ceil(detection.corners.max(axis=0) + 2 * cell_px), gray.shape[::-1]).astype(int)
    window = np.ascontiguousarray(gray[low[1] : high[1], low[0] : high[0]])
    corners = detection.corners - low
    warp = (_marker_to_image(corners, cells) @ template_to_marker).astype(np.float32)
    try:
        _, warp = cv2.findTransformECC(
            _template(family, detection.id, per_cell),
            window,
            warp,
            cv2.MOTION_HOMOGRAPHY,
            _ECC_CRITERIA,
            np.full(window.shape, 255, dtype=np.uint8),
            1,
        )
    except cv2.error:  # ECC diverged or the correlation vanished: keep the quad
        return detection
    square = np.array([[[0.0, 0.0], [cells, 0.0], [cells, cells], [0.0, cells]]])
    refined = cv2.perspectiveTransform(square, np.asarray(warp, np.float64) @ np.linalg.inv(template_to_marker))[0]
    if np.max(np.linalg.norm(refined - corners, axis=1)) > cell_px / 2:
        return detection
    return TagDetection(detection.id, np.asarray(refined + low, dtype=np.float64))


def detect_tags(
    image_rgb: npt.NDArray[np.uint8], family: str = "tag36h11", *, refine: bool = False, where: str = ""
) -> list[TagDetection]:
    """Every ``family`` tag in an RGB (or grey) image, sorted by id; ``refine`` aligns each tag's bitmap (ECC)."""
    dictionary = _dictionary(family, where)
    gray = _gray(image_rgb)
    corners, ids, rejected = _detector(family).detectMarkers(gray)
    found = [
        TagDetection(int(tag_id), quad.reshape(4, 2).astype(np.float64) - _APRILTAG_ORIGIN)
        for tag_id, quad in zip(() if ids is None else ids.ravel(), corners, strict=True)
    ]
    for quad in rejected:
        decoded = _decode(gray, quad.reshape(4, 2).astype(np.float64) - _APRILTAG_ORIGIN, dictionary)
        if decoded is not None and not _is_duplicate(decoded, found):
            found.append(decoded)
    if refine:
        cells = int(dictionary.markerSize) + 2
        found = [_refine(gray.astype(np.float32), detection, family, cells) for detection in found]
    return sorted(found, key=lambda detection: (detection.id, *detection.corners.mean(axis=0)))


# -- pose -----------------------------------------------------------------------------------


def _tag_corners(body_tag: npt.NDArray[np.floating[Any]], size_mm: float) -> FloatArray:
    """A tag's corners (4, 3) in the body frame, in detection order: s/2 (-1, 1), (1, 1), (1, -1), (-1, -1)."""
    half = size_mm / 2.0
    local = np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]])
    matrix = np.asarray(body_tag, dtype=np.float64)
    return np.asarray(local @ matrix[:3, :3].T + matrix[:3, 3])


def _seen_once(detections: Sequence[TagDetection], layout: Mapping[int, Any]) -> dict[int, TagDetection]:
    """The layout tags seen exactly once: a layout id seen twice cannot be told apart, so neither is used."""
    counts: dict[int, int] = {}
    for detection in detections:
        counts[detection.id] = counts.get(detection.id, 0) + 1
    return {detection.id: detection for detection in detections if detection.id in layout and counts[detection.id] == 1}


def _is_planar(points: FloatArray) -> bool:
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return bool(singular[2] <= 1e-6 * singular[0])


@dataclass(frozen=True)
class _Problem:
    object_points: FloatArray  # (N, 3) body frame, mm
    image_points: FloatArray  # (N, 2) px
    camera: FloatArray
    distortion: FloatArray

    def rms(self, rotation: FloatArray, translation: FloatArray) -> float:
        projected, _ = cv2.projectPoints(self.object_points, rotation, translation, self.camera, self.distortion)
        return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - self.image_points) ** 2, axis=1))))

    def solve(self) -> tuple[FloatArray, FloatArray]:
        """Rotation and translation vectors: IPPE for coplanar corners (both planar poses), else SQPnP; then LM."""
        method = cv2.SOLVEPNP_IPPE if _is_planar(self.object_points) else cv2.SOLVEPNP_SQPNP
        _, rotations, translations, _ = cv2.solvePnPGeneric(
            self.object_points, self.image_points, self.camera, self.distortion, flags=method
        )
        poses = [
            (np.asarray(r, np.float64), np.asarray(t, np.float64)) for r, t in zip(rotations, translations, strict=True)
        ]
        start = min(poses, key=lambda pose: self.rms(*pose))
        rotation, translation = cv2.solvePnPRefineLM(
            self.object_points, self.image_points, self.camera, self.distortion, *start
        )
        return np.asarray(rotation, dtype=np.float64), np.asarray(translation, dtype=np.float64)


def estimate_body_pose(
    detections: Sequence[TagDetection],
    layout: Mapping[int, npt.NDArray[np.floating[Any]]],
    tag_size_mm: float | None,
    intrinsics: npt.NDArray[np.floating[Any]],
    distortion: npt.NDArray[np.floating[Any]] | None = None,
    *,
    where: str = "",
) -> TagPose | None:
    """T_view_body from one PnP over the corners of every layout tag seen; None when no layout tag is seen.

    ``layout`` maps tag id to T_body_tag (mm); ``tag_size_mm`` is the black square's edge. Ids not
    in the layout are ignored, and so is a layout id seen more than once.
    """
    if tag_size_mm is None or not tag_size_mm > 0:
        raise ConversionError(f"{_prefix(where)}tag size not given; set body.pose.size_mm in the mapping")
    seen = _seen_once(detections, layout)
    if not seen:
        return None
    ids = tuple(sorted(seen))
    problem = _Problem(
        np.concatenate([_tag_corners(layout[tag_id], float(tag_size_mm)) for tag_id in ids]),
        np.concatenate([np.asarray(seen[tag_id].corners, dtype=np.float64) for tag_id in ids]),
        np.asarray(intrinsics, dtype=np.float64),
        np.zeros(5) if distortion is None else np.asarray(distortion, dtype=np.float64).ravel(),
    )
    rotation, translation = problem.solve()
    view_body = np.eye(4)
    view_body[:3, :3] = cv2.Rodrigues(rotation)[0]
    view_body[:3, 3] = translation.ravel()
    return TagPose(view_body, ids, problem.rms(rotation, translation))
