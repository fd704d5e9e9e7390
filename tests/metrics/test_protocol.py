"""Protocol 1.1 on simulated frames built from the geometry: the depth test, the oracle and the floor."""

from __future__ import annotations

import numpy as np
import pytest

from softprop_data.metrics import (
    Surface,
    ViewGeometry,
    frame_seed,
    sample_surface,
    score_view,
    surface_area,
    visible_points,
)

K = np.array([[120.0, 0.0, 64.0], [0.0, 120.0, 48.0], [0.0, 0.0, 1.0]])  # 128 x 96 depth image
WIDTH, HEIGHT = 128, 96
BACKGROUND, BODY, OCCLUDER, UNKNOWN = 0, 1, 2, 3


def ellipsoid(radii: tuple[float, float, float] = (100.0, 80.0, 60.0), rings: int = 24, segments: int = 48):
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    vertices = np.concatenate([[[0, 0, 1.0]], ring, [[0, 0, -1.0]]]) * np.array(radii)
    faces = [[0, 1 + (j + 1) % segments, 1 + j] for j in range(segments)]
    for i in range(rings - 2):
        for j in range(segments):
            a, b = 1 + i * segments + j, 1 + i * segments + (j + 1) % segments
            faces += [[a, b, b + segments], [a, b + segments, a + segments]]
    last, bottom = 1 + (rings - 2) * segments, len(vertices) - 1
    faces += [[last + j, last + (j + 1) % segments, bottom] for j in range(segments)]
    return vertices, np.array(faces)


def pose(angle: float, distance: float = 700.0) -> np.ndarray:
    """T_view_body: the body turned by ``angle`` about y, ``distance`` mm in front of the camera."""
    c, s = np.cos(angle), np.sin(angle)
    matrix = np.eye(4)
    matrix[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    matrix[2, 3] = distance
    return matrix


def exactly_seen(points: np.ndarray, T: np.ndarray, radii: tuple[float, float, float] = (100.0, 80.0, 60.0)):
    """What a Kinect sees of the convex ellipsoid: the points whose normal faces the camera at less than
    80 degrees (the simulator's grazing cut-off), in the image."""
    camera = np.linalg.inv(T)[:3, 3]
    normals = points / np.square(radii)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    rays = camera - points
    facing = np.einsum("ij,ij->i", normals, rays) / np.linalg.norm(rays, axis=1)
    view = points @ T[:3, :3].T + T[:3, 3]
    u = view[:, 0] / view[:, 2] * K[0, 0] + K[0, 2]
    v = view[:, 1] / view[:, 2] * K[1, 1] + K[1, 2]
    return (facing > 0.17) & (u > -0.5) & (u < WIDTH - 0.5) & (v > -0.5) & (v < HEIGHT - 0.5)


def frame(angle: float, hand: bool = False, seed: int = 0):
    """(truth vertices, faces, GT cloud, geometry): the sensor's view of the noiseless surface, with noise."""
    vertices, faces = ellipsoid()
    T = pose(angle)
    dense = sample_surface(vertices, faces, 40_000, seed)
    seen = exactly_seen(dense, T)
    view = dense[seen] @ T[:3, :3].T + T[:3, 3]
    u = np.floor(view[:, 0] / view[:, 2] * K[0, 0] + K[0, 2] + 0.5).astype(int)
    v = np.floor(view[:, 1] / view[:, 2] * K[1, 1] + K[1, 2] + 0.5).astype(int)
    classes = np.zeros((HEIGHT, WIDTH), np.uint8)
    classes[v, u] = BODY
    gt = dense[seen][::4]
    if hand:  # a hand in front of the body's right part: the view saw neither the body there nor GT points
        classes[30:70, 70:100] = OCCLUDER
        keep = ~((v >= 30) & (v < 70) & (u >= 70) & (u < 100))[::4]
        gt = gt[keep]
    rng = np.random.default_rng(seed)
    gt = gt + rng.normal(scale=0.6 + 1.4e-6 * 700.0**2, size=gt.shape) * np.array([0.2, 0.2, 1.0])
    return vertices, faces, gt, ViewGeometry(T, K, (WIDTH, HEIGHT), classes)


def test_points_hidden_by_an_occluder_unknown_pixels_or_the_cloud_itself_are_not_visible() -> None:
    T = pose(0.0, 100.0)
    camera = np.array([[10.0, 0, 2.0], [0, 10.0, 1.0], [0, 0, 1]])  # 5 x 3 image
    classes = np.array([[0, 1, 1, 1, 2], [0, 1, 1, 1, 3], [0, 1, 1, 1, 1]], np.uint8)
    points = np.array(
        [
            [0.0, 0.0, 0.0],  # (u, v) = (2, 1), body: visible
            [0.0, 0.0, 50.0],  # same pixel, 50 mm behind the first: hidden by the cloud itself
            [20.0, -10.0, 0.0],  # (4, 0), occluder: hidden
            [20.0, 0.0, 0.0],  # (4, 1), unknown: hidden
            [-20.0, 0.0, 0.0],  # (0, 1), background: visible (overshoot is charged)
            [50.0, 0.0, 0.0],  # outside the image
            [0.0, 0.0, -150.0],  # behind the camera
            [0.0, 0.0, 1.0],  # 1 mm behind the first, within the tolerance: visible
        ]
    )
    got = visible_points(points, T, camera, classes, spacing_mm=1.0)
    np.testing.assert_array_equal(got, [True, False, False, False, True, False, False, True])
    mask = classes == BODY  # a 1.0 mask: false pixels are UNKNOWN, so background no longer counts
    assert not visible_points(points, T, camera, mask, spacing_mm=1.0)[4]


def test_the_oracle_is_seeded_by_the_uid_and_uniform_by_area() -> None:
    vertices, faces = ellipsoid((100.0, 100.0, 100.0))
    first = sample_surface(vertices, faces, 5000, frame_seed("s0/000001"))
    np.testing.assert_array_equal(first, sample_surface(vertices, faces, 5000, frame_seed("s0/000001")))
    assert not np.array_equal(first, sample_surface(vertices, faces, 5000, frame_seed("s0/000002")))
    assert frame_seed("a") == int.from_bytes(__import__("hashlib").sha256(b"a").digest()[:8], "little")
    assert np.allclose(np.linalg.norm(first, axis=1), 100.0, atol=1.0)  # on the surface
    assert np.abs(np.mean(first[:, 2] > 0) - 0.5) < 0.03  # halves of equal area get equal shares
    assert surface_area(vertices, faces) == pytest.approx(4 * np.pi * 100.0**2, rel=0.02)


@pytest.mark.parametrize("angle", [0.0, 0.9])
def test_the_dense_truth_scores_near_the_floor_visibly_and_pays_for_its_hidden_side_plainly(angle: float) -> None:
    vertices, faces, gt, geometry = frame(angle)
    prediction = sample_surface(vertices, faces, 20_000, 7)  # the whole body, as a /views/all would
    surface = Surface(vertices, faces, len(prediction), frame_seed("s0/000000"))
    scores = score_view(prediction, gt, geometry, surface=surface)
    assert scores.visible is not None and scores.floor is not None
    assert scores.visible["hausdorff_mm"] < 1.5 * scores.floor["visible_hausdorff_mm"] + 2.0
    assert scores.visible["hd95_mm"] < scores.floor["visible_hd95_mm"] + 1.5
    assert scores.plain["hausdorff_mm"] > 3 * scores.visible["hausdorff_mm"]  # the back was never seen
    inflated = score_view(prediction * 1.1, gt, geometry)
    assert inflated.visible is not None and inflated.visible["hd95_mm"] > scores.visible["hd95_mm"] + 3.0


def test_a_region_hidden_by_a_hand_is_not_charged() -> None:
    vertices, faces, gt, geometry = frame(0.3, hand=True)
    prediction = sample_surface(vertices, faces, 20_000, 7)
    T = geometry.T_view_body
    view = prediction @ T[:3, :3].T + T[:3, 3]
    u = view[:, 0] / view[:, 2] * K[0, 0] + K[0, 2]
    v = view[:, 1] / view[:, 2] * K[1, 1] + K[1, 2]
    under_hand = (u > 71) & (u < 98) & (v > 31) & (v < 68)
    wrong = prediction.copy()
    wrong[under_hand] *= 1.2  # anything at all behind the hand
    right, changed = score_view(prediction, gt, geometry), score_view(wrong, gt, geometry)
    assert right.visible is not None and changed.visible is not None
    assert changed.visible["hausdorff_pred_to_gt_mm"] == pytest.approx(right.visible["hausdorff_pred_to_gt_mm"], 0.05)
    assert changed.plain["hausdorff_pred_to_gt_mm"] > 2 * right.plain["hausdorff_pred_to_gt_mm"] / 3


SENSITIVITY = {"radius_factor": (1.25, 5.0), "sigma_scale": (1.5, 6.0)}  # each parameter x0.5 and x2


def test_visible_scores_move_little_when_radius_or_tolerance_vary_by_half_to_double() -> None:
    changes: dict[str, float] = {}
    for angle in (0.0, 0.9):
        vertices, faces, gt, geometry = frame(angle)
        prediction = sample_surface(vertices, faces, 20_000, 3)
        base = score_view(prediction, gt, geometry).visible
        assert base is not None
        for name, values in SENSITIVITY.items():
            for value in values:
                moved = score_view(prediction, gt, geometry, **{name: value}).visible  # type: ignore[arg-type]
                assert moved is not None
                for key in ("hausdorff_mm", "hd95_mm", "chamfer_mm"):
                    change = abs(moved[key] / base[key] - 1.0)
                    changes[f"{name} {key}"] = max(changes.get(f"{name} {key}", 0.0), change)
    print({key: round(100 * value, 1) for key, value in changes.items()})  # the figures in docs/scoring.md
    assert max(changes.values()) < 0.1  # measured: radius <= 0, 0.8, 0.5 %; tolerance <= 0, 1.4, 1.0 % (H, hd95, CD)
