"""AprilTags are found where they are, and the tags a body carries give its pose in the camera."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from softprop_data.capture.tags import TagDetection, detect_tags, estimate_body_pose
from softprop_data.errors import ConversionError
from softprop_data.records.messages import ImageMessage
from softprop_data.simulate.simulator import Simulation, SimulationConfig

PHOTOS = Path(__file__).resolve().parents[3] / "shared" / "external" / "apriltag"  # ../shared from the repo root
# The .txt files are the AprilTag C library's own detections (its test/test_detection.c):
# "id, (x y) x 4" with det->p[0..3], which is OpenCV's top-right, top-left, bottom-left,
# bottom-right, and with pixel centres at +0.5 where OpenCV puts them at integers.
APRILTAG_TO_OPENCV_ORDER = [1, 0, 3, 2]
APRILTAG_PIXEL_ORIGIN = 0.5

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
SIZE_MM = 55.0


def rotation(axis: tuple[float, float, float], degrees: float) -> np.ndarray:
    vector = np.radians(degrees) * np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.asarray(cv2.Rodrigues(vector)[0])


def pose(axis: tuple[float, float, float], degrees: float, translation: tuple[float, float, float]) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation(axis, degrees)
    matrix[:3, 3] = translation
    return matrix


def belly_layout() -> dict[int, np.ndarray]:
    """Four coplanar tags 72 mm apart, facing the body's -y (the toy's layout)."""
    facing = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    layout = {}
    for tag_id, (x, z) in enumerate(((-36.0, 82.0), (36.0, 82.0), (-36.0, 10.0), (36.0, 10.0))):
        layout[tag_id] = np.eye(4)
        layout[tag_id][:3, :3], layout[tag_id][:3, 3] = facing, (x, -86.0, z)
    return layout


T_VIEW_BODY = pose((0.3, 1.0, 0.2), 160.0, (15.0, -20.0, 800.0))  # the belly faces the camera, tilted


def project(view_body: np.ndarray, body_tag: np.ndarray, distortion: np.ndarray | None = None) -> np.ndarray:
    half = SIZE_MM / 2
    local = np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]])
    view_tag = view_body @ body_tag
    rotation_vector = cv2.Rodrigues(view_tag[:3, :3])[0]
    coefficients = np.zeros(5) if distortion is None else distortion
    points, _ = cv2.projectPoints(local, rotation_vector, view_tag[:3, 3], K, coefficients)
    return np.asarray(points.reshape(4, 2))


def seen(layout: dict[int, np.ndarray], ids: list[int], distortion: np.ndarray | None = None) -> list[TagDetection]:
    return [TagDetection(tag_id, project(T_VIEW_BODY, layout[tag_id], distortion)) for tag_id in ids]


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Translation error (mm) and rotation error (degrees) between two T_view_body."""
    difference = np.linalg.inv(truth) @ estimate
    angle = np.degrees(np.arccos(np.clip((np.trace(difference[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), float(angle)


# -- estimate_body_pose ---------------------------------------------------------------------


def test_the_body_pose_from_exact_corners_of_several_tags_is_exact() -> None:
    layout = belly_layout()
    result = estimate_body_pose(seen(layout, [3, 0, 2, 1]), layout, SIZE_MM, K)
    assert result is not None
    np.testing.assert_allclose(result.T_view_body, T_VIEW_BODY, atol=1e-6)
    assert result.tags_seen == (0, 1, 2, 3)
    assert result.reprojection_error_px < 1e-6


def test_one_tag_alone_gives_the_body_pose() -> None:
    layout = belly_layout()
    result = estimate_body_pose(seen(layout, [2]), layout, SIZE_MM, K)
    assert result is not None
    np.testing.assert_allclose(result.T_view_body, T_VIEW_BODY, atol=1e-5)
    assert result.tags_seen == (2,)


def test_tags_on_different_faces_fuse_into_one_pose() -> None:
    layout = {0: belly_layout()[0], 7: belly_layout()[1] @ pose((0.0, 1.0, 0.0), 35.0, (0.0, 0.0, 10.0))}
    result = estimate_body_pose(seen(layout, [0, 7]), layout, SIZE_MM, K)
    assert result is not None
    np.testing.assert_allclose(result.T_view_body, T_VIEW_BODY, atol=1e-5)


def test_the_lens_distortion_given_is_taken_into_account() -> None:
    layout = belly_layout()
    distortion = np.array([-0.2, 0.05, 0.001, -0.002, 0.0])
    result = estimate_body_pose(seen(layout, [0, 1, 2, 3], distortion), layout, SIZE_MM, K, distortion)
    assert result is not None
    np.testing.assert_allclose(result.T_view_body, T_VIEW_BODY, atol=1e-5)


def test_ids_outside_the_layout_are_ignored_and_unseen_layout_tags_are_fine() -> None:
    layout = belly_layout()
    stranger = TagDetection(42, np.array([[0.0, 0.0], [9.0, 0.0], [9.0, 9.0], [0.0, 9.0]]))
    result = estimate_body_pose([*seen(layout, [1, 3]), stranger], layout, SIZE_MM, K)
    assert result is not None
    assert result.tags_seen == (1, 3)
    np.testing.assert_allclose(result.T_view_body, T_VIEW_BODY, atol=1e-5)


def test_a_layout_tag_seen_twice_is_left_out() -> None:
    layout = belly_layout()
    impostor = TagDetection(0, seen(layout, [0])[0].corners + 40.0)
    result = estimate_body_pose([*seen(layout, [0, 1, 2]), impostor], layout, SIZE_MM, K)
    assert result is not None
    assert result.tags_seen == (1, 2)
    assert result.reprojection_error_px < 1e-6


def test_no_layout_tag_seen_gives_no_pose() -> None:
    layout = belly_layout()
    assert estimate_body_pose([], layout, SIZE_MM, K) is None
    assert estimate_body_pose(seen({9: layout[0]}, [9]), layout, SIZE_MM, K) is None


@pytest.mark.parametrize("size", [None, 0.0, -55.0])
def test_a_missing_tag_size_is_refused_naming_where(size: float | None) -> None:
    layout = belly_layout()
    with pytest.raises(
        ConversionError, match=r"^kinect0 frame 1700000000: tag size not given; set body\.pose\.size_mm"
    ):
        estimate_body_pose(seen(layout, [0]), layout, size, K, where="kinect0 frame 1700000000")


# -- detect_tags ----------------------------------------------------------------------------


def test_an_image_without_tags_gives_no_detection_and_no_pose() -> None:
    image = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    detections = detect_tags(image)
    assert detections == []
    assert estimate_body_pose(detections, belly_layout(), SIZE_MM, K) is None


def test_an_unknown_tag_family_is_refused_naming_where() -> None:
    with pytest.raises(
        ConversionError, match=r"^kinect0 frame 5: unknown tag family 'tag99h1'; set body\.pose\.family"
    ):
        detect_tags(np.zeros((16, 16, 3), dtype=np.uint8), "tag99h1", where="kinect0 frame 5")


def render_tag(tag_id: int, corners: np.ndarray, supersample: int = 8) -> np.ndarray:
    """A 320x240 grey image of one tag (with its white margin) on mid grey, box-filtered (anti-aliased)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    cell = 16
    marker = np.pad(cv2.aruco.generateImageMarker(dictionary, tag_id, 8 * cell), cell, constant_values=255)
    # the black square's corners in the bitmap and, at supersample resolution, in the image
    square = np.array([[0, 0], [8, 0], [8, 8], [0, 8]], dtype=np.float64) * cell + cell - 0.5
    target = (corners + 0.5) * supersample - 0.5
    homography = cv2.getPerspectiveTransform(square.astype(np.float32), target.astype(np.float32))
    size = (320 * supersample, 240 * supersample)
    fine = cv2.warpPerspective(marker, homography, size, flags=cv2.INTER_LINEAR, borderValue=128)
    coarse = fine.reshape(240, supersample, 320, supersample).mean(axis=(1, 3))
    noisy = coarse + np.random.default_rng(tag_id).normal(0.0, 1.0, coarse.shape)
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def test_refine_locates_the_corners_of_a_sharp_small_tag_to_a_tenth_of_a_pixel() -> None:
    corners = np.array([[140.3, 101.7], [163.1, 104.2], [160.6, 126.8], [137.9, 124.1]])  # 23 px, turned 6 degrees
    image = render_tag(5, corners)
    (quad,) = detect_tags(image)
    (refined,) = detect_tags(image, refine=True)
    assert quad.id == refined.id == 5
    assert np.abs(quad.corners - corners).max() < 0.5
    assert np.abs(refined.corners - corners).max() < 0.1


def apriltag_truth(path: Path) -> list[tuple[int, np.ndarray]]:
    rows = []
    for line in path.read_text().splitlines():
        numbers = re.findall(r"-?\d+(?:\.\d+)?", line)
        if len(numbers) == 9:
            points = np.array(numbers[1:], dtype=np.float64).reshape(4, 2)
            rows.append((int(numbers[0]), points[APRILTAG_TO_OPENCV_ORDER] - APRILTAG_PIXEL_ORIGIN))
    return rows


@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"the AprilTag test photos are not at {PHOTOS}")
@pytest.mark.parametrize("photo", sorted(PHOTOS.glob("*.jpg")) if PHOTOS.is_dir() else [], ids=lambda p: p.stem)
def test_every_tag_of_a_real_photo_is_found_with_its_corners_within_a_pixel(photo: Path) -> None:
    image = cv2.cvtColor(cv2.imread(str(photo)), cv2.COLOR_BGR2RGB)
    detections = detect_tags(image)
    truth = apriltag_truth(photo.with_suffix(".txt"))
    assert truth
    for tag_id, corners in truth:
        errors = [np.abs(found.corners - corners).max() for found in detections if found.id == tag_id]
        assert errors and min(errors) < 1.0, f"tag {tag_id} at {corners.mean(axis=0).round(1)}: errors {errors}"


# -- the simulated toy ----------------------------------------------------------------------


@dataclass(frozen=True)
class ToyFrame:
    image: np.ndarray
    T_view_body: np.ndarray
    corners: dict[int, np.ndarray]  # true projections, OpenCV detection order


@pytest.fixture(scope="module")
def toy() -> tuple[Simulation, list[ToyFrame]]:
    # seed 7 holds the tags nearly upright, where point-sampled edges are the coarsest
    simulation = Simulation(SimulationConfig("toy", frames=20, sessions=1, seed=7))
    view = simulation.views[0]
    truth = simulation.clock_truth(0)["kinect0"]
    true_ns = dict(zip(truth["stamp_ns"], truth["true_ns"], strict=True))
    start = simulation.session_start_ns(0)
    tags = simulation.body.tags
    assert tags is not None
    frames = []
    for message in simulation.recording(0).messages():
        if isinstance(message, ImageMessage) and message.stream == "kinect0/color":
            world_body = simulation.state(0, (true_ns[message.time_ns] - start) / 1e9)[1]
            view_body = np.linalg.inv(view.extrinsics) @ world_body
            corners = {i: project_with(view.intrinsics, view_body @ tag, tags.size_mm) for i, tag in tags.poses.items()}
            frames.append(ToyFrame(np.asarray(message.image), view_body, corners))
    return simulation, frames


def project_with(intrinsics: np.ndarray, view_tag: np.ndarray, size_mm: float) -> np.ndarray:
    half = size_mm / 2
    local = np.array(
        [[-half, half, 0.0, 1.0], [half, half, 0.0, 1.0], [half, -half, 0.0, 1.0], [-half, -half, 0.0, 1.0]]
    )
    camera = (view_tag @ local.T)[:3]
    pixels = intrinsics @ camera
    return np.asarray((pixels[:2] / pixels[2]).T)


def test_every_toy_tag_is_found_in_every_colour_frame_within_a_pixel(toy: tuple[Simulation, list[ToyFrame]]) -> None:
    _, frames = toy
    assert len(frames) >= 15
    for frame in frames:
        detections = detect_tags(frame.image)
        assert [found.id for found in detections] == [0, 1, 2, 3]
        for found in detections:
            assert np.abs(found.corners - frame.corners[found.id]).max() < 1.0


def test_the_toy_pose_at_320x240_is_within_2_mm_and_half_a_degree(toy: tuple[Simulation, list[ToyFrame]]) -> None:
    simulation, frames = toy
    tags = simulation.body.tags
    assert tags is not None
    view = simulation.views[0]
    errors = []
    for frame in frames:
        result = estimate_body_pose(detect_tags(frame.image, refine=True), tags.poses, tags.size_mm, view.intrinsics)
        assert result is not None
        errors.append(pose_error(result.T_view_body, frame.T_view_body))
    translation, angle = np.max(errors, axis=0)
    assert translation < 2.0 and angle < 0.5, f"worst {translation:.2f} mm, {angle:.2f} degrees"
