"""Cleaning a depth view: chroma key against the simulator truth; crop, outliers, down-sampling against brute force."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from pykdtree.kdtree import KDTree

from softprop_data._open3d import open3d
from softprop_data.capture import cleaning
from softprop_data.capture.cleaning import (
    ChromaKey,
    CleanedView,
    CleaningOptions,
    HsvRange,
    clean_view,
    crop_mask,
    downsample,
    jump_edge_mask,
    outlier_mask,
    pixel_classes,
)
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import PixelClass
from softprop_data.simulate.render import CURTAIN_GREEN, GLOVE_BLUE, ExternalRender
from softprop_data.simulate.simulator import Simulation, SimulationConfig

FRAMES = range(0, 30, 6)


@functools.cache
def simulation(body: str) -> Simulation:
    return Simulation(SimulationConfig(body, frames=120, sessions=4, seed=0, max_points=10**7))  # type: ignore[arg-type]


@functools.cache
def captures(body: str, session: int) -> list[tuple[ExternalRender, np.ndarray]]:
    """Renders of view 0 at a few frames, each with T_body_view."""
    sim = simulation(body)
    signals, rng = sim._signals(session), np.random.default_rng(session)
    result = []
    for frame in FRAMES:
        scene = sim._scene(session, frame / 30.0, signals)
        render = sim._render_view(scene, sim.views[0], rng, True)
        result.append((render, np.linalg.inv(scene.frame.world_body) @ sim.views[0].extrinsics))
    return result


def clean(body: str, render: ExternalRender, T_body_view: np.ndarray, options: CleaningOptions) -> CleanedView:
    view = simulation(body).views[0]
    width, height = view.resolution
    return clean_view(
        render.depth, 1.0, view.intrinsics, render.color, options, T_body_view, width=width, height=height, where="w"
    )


# -- chroma key ---------------------------------------------------------------------------


@pytest.mark.parametrize(("body", "session"), [("toy", 0), ("balloon", 1), ("balloon", 2)])
def test_the_chroma_key_keeps_the_body_and_removes_curtain_and_gloves(body: str, session: int) -> None:
    key = ChromaKey()
    kept = truth = true_kept = 0
    for render, _ in captures(body, session):
        keep = key.keep_mask(render.color) & (render.depth > 0)
        kept, truth, true_kept = (
            kept + keep.sum(),
            truth + render.visibility.sum(),
            true_kept + (keep & render.visibility).sum(),
        )
    recall, precision = true_kept / truth, true_kept / kept
    assert recall > 0.99, f"recall {recall:.4f}"
    assert precision > 0.99, f"precision {precision:.4f}"


def test_the_chroma_key_flags_the_hands_that_hide_the_balloon() -> None:
    key = ChromaKey()
    hidden = flagged = 0
    for render, _ in captures("balloon", 1) + captures("balloon", 2):
        assert render.pixel_class is not None
        occluded = render.pixel_class == PixelClass.OCCLUDER
        hidden += occluded.sum()
        flagged += (key.occluder_mask(render.color) & occluded).sum()
    assert hidden > 1000
    assert flagged / hidden > 0.95, f"{flagged / hidden:.4f} of occluded pixels flagged"


def shaded(rgb: np.ndarray, shades: np.ndarray) -> np.ndarray:
    return np.clip(rgb[None, :] * shades[:, None], 0, 255).astype(np.uint8)[None]


def test_default_ranges_cover_shaded_curtain_and_glove_but_no_body_colour() -> None:
    shades = np.linspace(0.45, 1.0, 12)
    key = ChromaKey()
    curtain, glove = shaded(CURTAIN_GREEN, shades), shaded(GLOVE_BLUE, shades)
    assert not key.keep_mask(curtain).any() and not key.occluder_mask(curtain).any()
    assert not key.keep_mask(glove).any() and key.occluder_mask(glove).all()
    for body_colour in [(205, 60, 55), (238, 238, 236), (215, 215, 225), (20, 20, 20), (235, 235, 235)]:
        image = shaded(np.array(body_colour, dtype=float), shades)
        assert key.keep_mask(image).all(), body_colour


def test_a_hue_range_with_low_above_high_wraps_through_red() -> None:
    red = HsvRange((170, 100, 50), (10, 255, 255))
    image = np.array([[[255, 0, 20], [255, 20, 0], [0, 255, 0]]], dtype=np.uint8)  # magenta-red, orange-red, green
    key = ChromaKey(background=(red,), gloves=())
    assert key.keep_mask(image).tolist() == [[False, False, True]]


# -- crop, outliers, down-sampling ----------------------------------------------------------


def test_crop_keeps_points_within_the_depth_range_and_the_body_box() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-500, 1500, size=(500, 3))
    angle = 0.4
    T = np.eye(4)
    T[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    T[:3, 3] = [10.0, -20.0, -700.0]
    box = np.array([[-300.0, -200.0, -100.0], [400.0, 300.0, 500.0]])
    mask = crop_mask(points, range_mm=(200.0, 1200.0), box_mm=box, T_box_points=T)
    expected = []
    for point in points:
        body = (T @ np.append(point, 1.0))[:3]
        expected.append(200.0 <= point[2] <= 1200.0 and all(box[0] <= body) and all(body <= box[1]))
    assert mask.tolist() == expected
    assert 0 < mask.sum() < len(points)
    assert crop_mask(points, range_mm=None, box_mm=None, T_box_points=None).all()


def brute_force_outliers(points: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    distances = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    mean = np.sort(distances, axis=1)[:, 1 : k + 1].mean(axis=1)
    return mean > mean.mean() + std_ratio * mean.std(ddof=1)


@pytest.mark.parametrize(("k", "std_ratio"), [(20, 2.0), (5, 1.0), (8, 3.0)])
def test_outliers_match_a_brute_force_reference_and_open3d(k: int, std_ratio: float) -> None:
    rng = np.random.default_rng(k)
    surface = rng.normal(size=(300, 3)) * [100.0, 100.0, 2.0]
    flying = rng.uniform(-400.0, 400.0, size=(12, 3))
    flying[:, 2] = rng.choice([-1.0, 1.0], size=12) * rng.uniform(150.0, 400.0, size=12)  # well off the sheet
    points = np.concatenate([surface, flying])
    mask = outlier_mask(points, k, std_ratio)
    np.testing.assert_array_equal(mask, brute_force_outliers(points, k, std_ratio))
    o3d = open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, inliers = cloud.remove_statistical_outlier(nb_neighbors=k + 1, std_ratio=std_ratio)
    assert np.flatnonzero(~mask).tolist() == sorted(inliers)
    if std_ratio <= 2.0:
        assert mask[300:].all()


def test_outliers_of_tiny_clouds_are_none() -> None:
    assert outlier_mask(np.zeros((0, 3))).shape == (0,)
    assert not outlier_mask(np.array([[0.0, 0, 0], [1, 0, 0]])).any()


def surface_points(count: int, seed: int = 0) -> np.ndarray:
    """A wavy sheet, denser on one side, like a view of a body."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 1.0, size=(count, 2)) ** [2.0, 1.0] * 300.0
    return np.column_stack([xy, 20.0 * np.sin(xy[:, 0] / 40.0)])


def test_random_downsampling_is_uniform_seeded_and_sorted() -> None:
    points = surface_points(10_000)
    first = downsample(points, 4096, seed=3)
    assert len(first) == 4096 and np.all(np.diff(first) > 0)
    np.testing.assert_array_equal(first, downsample(points, 4096, seed=3))
    assert not np.array_equal(first, downsample(points, 4096, seed=4))
    halves = np.histogram(first, bins=2, range=(0, len(points)))[0]
    assert abs(halves[0] - halves[1]) < 200
    np.testing.assert_array_equal(downsample(points[:100], 4096), np.arange(100))


def coverage(points: np.ndarray, chosen: np.ndarray) -> float:
    """The farthest any point lies from the chosen ones."""
    distances, _ = KDTree(points[chosen]).query(points)
    return float(distances.max())


def test_voxel_downsampling_bounds_the_count_and_covers_the_cloud_evenly() -> None:
    points = surface_points(20_000, seed=2)
    chosen = downsample(points, 1000, "voxel")
    assert 900 <= len(chosen) <= 1000
    assert np.all(np.diff(chosen) > 0)
    random = downsample(points, len(chosen), "random")
    assert coverage(points, chosen) < 0.6 * coverage(points, random)


# -- clean_view -----------------------------------------------------------------------------


@pytest.mark.parametrize(("body", "session"), [("toy", 0), ("balloon", 1)])
def test_clean_view_gives_bounded_body_points_of_the_true_surface(body: str, session: int) -> None:
    render, T_body_view = captures(body, session)[0]
    cleaned = clean(body, render, T_body_view, CleaningOptions())
    assert cleaned.points_body.dtype == np.float32 and len(cleaned.points_body) == 4096
    assert not (cleaned.visibility & ~render.visibility).any()
    assert cleaned.visibility.sum() > 0.9 * render.visibility.sum()
    assert cleaned.visibility[cleaned.rows, cleaned.columns].all()
    distances, _ = KDTree(render.points_body.astype(np.float64)).query(cleaned.points_body.astype(np.float64))
    assert distances.max() < 1e-3
    assert cleaned.colors is not None
    np.testing.assert_array_equal(cleaned.colors, render.color[cleaned.rows, cleaned.columns])
    if body == "balloon":
        assert cleaned.occluders.sum() > 100


def test_clean_view_without_colour_or_cleaning_steps_keeps_every_valid_pixel() -> None:
    render, T_body_view = captures("balloon", 1)[0]
    view = simulation("balloon").views[0]
    options = CleaningOptions(outlier_neighbours=0, target_points=None)
    cleaned = clean_view(
        render.depth, 1.0, view.intrinsics, None, options, T_body_view, width=320, height=240, where="w"
    )
    np.testing.assert_array_equal(cleaned.visibility, render.depth > 0)
    assert cleaned.colors is None and not cleaned.occluders.any()
    assert cleaned.pixel_class is None  # no colour image: no RGB-D, no pixel classes


def test_a_crop_that_removes_every_point_names_the_view_and_frame() -> None:
    render, T_body_view = captures("balloon", 1)[0]
    with pytest.raises(
        ConversionError, match=r"view kinect0 in frame 7: the crop removes every point; widen range_mm or box_mm"
    ):
        clean_view(
            render.depth,
            1.0,
            simulation("balloon").views[0].intrinsics,
            render.color,
            CleaningOptions(range_mm=(10.0, 50.0)),
            T_body_view,
            width=320,
            height=240,
            where="view kinect0 in frame 7",
        )


def test_the_body_box_crops_in_the_body_frame() -> None:
    render, T_body_view = captures("toy", 0)[0]
    box = ((-1000.0, -1000.0, 45.0), (1000.0, 1000.0, 1000.0))  # above the torso centre
    cleaned = clean("toy", render, T_body_view, CleaningOptions(box_mm=box, target_points=None))
    assert cleaned.points_body[:, 2].min() >= 45.0 - 1e-3
    full = clean("toy", render, T_body_view, CleaningOptions(target_points=None))
    assert 0.2 * len(full.points_body) < len(cleaned.points_body) < 0.8 * len(full.points_body)


def test_a_depth_image_of_another_size_than_its_intrinsics_is_refused() -> None:
    render, T_body_view = captures("balloon", 1)[0]
    with pytest.raises(ConversionError, match=r"view kinect1 in frame 3.*640x480"):
        clean_view(
            render.depth,
            1.0,
            simulation("balloon").views[0].intrinsics,
            render.color,
            CleaningOptions(),
            T_body_view,
            width=640,
            height=480,
            where="view kinect1 in frame 3",
        )


# -- pixel classes ----------------------------------------------------------------------------

BODY, OCCLUDER, BACKGROUND = PixelClass.BODY, PixelClass.OCCLUDER, PixelClass.BACKGROUND


def synthetic_rgbd() -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """A 60x40 RGB-D frame: a red body 1 m away, a gloved hand and a grey tool in front of it, a green
    curtain and a grey wall behind it, and pixels without a return on the body and on the hand."""
    height, width = 40, 60
    rows, columns = np.mgrid[0:height, 0:width]
    depth = np.full((height, width), 1500, dtype=np.uint16)
    color = np.tile(CURTAIN_GREEN.astype(np.uint8), (height, width, 1))
    regions = {
        "body": (rows - 20) ** 2 + (columns - 30) ** 2 <= 14**2,
        "hand": (rows >= 12) & (rows < 28) & (columns >= 10) & (columns < 24),
        "tool": (rows >= 14) & (rows < 22) & (columns >= 36) & (columns < 40),
        "wall": (rows < 6) & (columns >= 50),
    }
    regions["hand_no_return"] = regions["hand"] & (rows >= 24)
    regions["body_no_return"] = regions["body"] & ~regions["hand"] & ~regions["tool"] & (columns == 30) & (rows < 12)
    for name, z, rgb in [
        ("body", 1000 + (rows - 20), (205, 60, 55)),  # tilted: rows below the centre are farther
        ("hand", 800, GLOVE_BLUE),
        ("tool", 700, (150, 150, 150)),
        ("wall", 2000, (150, 150, 150)),
    ]:
        depth[regions[name]] = np.broadcast_to(z, depth.shape)[regions[name]]
        color[regions[name]] = np.asarray(rgb, dtype=np.uint8)
    depth[regions["hand_no_return"] | regions["body_no_return"]] = 0
    return depth, color, regions


def test_an_rgbd_view_classes_its_pixels_as_body_occluder_or_background() -> None:
    depth, color, regions = synthetic_rgbd()
    intrinsics = np.array([[50.0, 0.0, 30.0], [0.0, 50.0, 20.0], [0.0, 0.0, 1.0]])
    T_body_view = np.eye(4)
    T_body_view[2, 3] = -1000.0  # the body's centre is the body frame's origin
    box = ((-1000.0, -1000.0, -100.0), (1000.0, 1000.0, 100.0))  # the crop takes out the tool and the wall
    options = CleaningOptions(box_mm=box, outlier_neighbours=0, target_points=None)
    cleaned = clean_view(depth, 1.0, intrinsics, color, options, T_body_view, width=60, height=40, where="w")
    assert cleaned.pixel_class is not None and cleaned.pixel_class.dtype == np.uint8
    body = regions["body"] & ~regions["hand"] & ~regions["tool"] & ~regions["body_no_return"]
    occluder = (regions["hand"] & ~regions["hand_no_return"]) | regions["tool"]
    expected = np.full(depth.shape, BACKGROUND)  # curtain, wall (behind the body), no return
    expected[occluder] = OCCLUDER
    expected[body] = BODY
    np.testing.assert_array_equal(cleaned.pixel_class, expected)
    np.testing.assert_array_equal(cleaned.pixel_class == BODY, cleaned.visibility)


def test_a_return_behind_the_farthest_body_point_is_background_and_one_in_front_an_occluder() -> None:
    z = np.array([[0.0, 900.0, 1000.0, 1100.0, 1100.5, np.nan]])
    body = np.array([[False, False, True, True, False, False]])
    assert pixel_classes(z, body).tolist() == [[BACKGROUND, OCCLUDER, BODY, BODY, BACKGROUND, BACKGROUND]]
    keyed = np.array([[False, True, False, False, False, False]])
    assert pixel_classes(z, body, keyed).tolist() == [[BACKGROUND, BACKGROUND, BODY, BODY, BACKGROUND, BACKGROUND]]
    assert (pixel_classes(z, np.zeros_like(body)) == BACKGROUND).all()  # no body: nothing to be in front of


def test_converted_pixel_classes_agree_with_the_simulator_ray_cast() -> None:
    hidden = found = body = body_agrees = 0
    for render, T_body_view in captures("balloon", 1) + captures("balloon", 2):
        cleaned = clean("balloon", render, T_body_view, CleaningOptions())
        assert cleaned.pixel_class is not None and render.pixel_class is not None
        occluded = (render.pixel_class == OCCLUDER) & (render.depth > 0)
        hidden, found = hidden + occluded.sum(), found + (occluded & (cleaned.pixel_class == OCCLUDER)).sum()
        kept = cleaned.pixel_class == BODY
        body, body_agrees = body + kept.sum(), body_agrees + (kept & (render.pixel_class == BODY)).sum()
    assert hidden > 1000
    assert found / hidden > 0.95, f"{found / hidden:.4f} of the hands' pixels in front of the body are occluders"
    assert body_agrees / body > 0.99, f"{body_agrees / body:.4f} of converted body pixels are the body"


def _jump_edges_by_loops(z: np.ndarray, jump_mm: float, relative: float) -> np.ndarray:
    height, width = z.shape
    out = np.zeros(z.shape, dtype=bool)
    for r in range(height):
        for c in range(width):
            if not z[r, c] > 0:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr or dc) and 0 <= rr < height and 0 <= cc < width and z[rr, cc] > 0:
                        out[r, c] |= z[r, c] - z[rr, cc] > max(jump_mm, relative * z[r, c])
    return out


@pytest.mark.parametrize("seed", range(5))
def test_the_jump_edge_mask_marks_returns_behind_a_neighbour_like_a_pixel_by_pixel_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    z = rng.choice([0.0, 700.0, 705.0, 760.0, 1500.0], size=(17, 23)) + rng.normal(0.0, 3.0, (17, 23))
    z[z < 100] = 0.0
    np.testing.assert_array_equal(jump_edge_mask(z, 12.0, 0.01), _jump_edges_by_loops(z, 12.0, 0.01))


def test_the_jump_edge_mask_keeps_the_near_edge_and_a_slanted_surface() -> None:
    slanted = np.tile(700.0 + 8.0 * np.arange(20.0), (10, 1))  # 8 mm per pixel, below the 12 mm threshold
    assert not jump_edge_mask(slanted, 12.0).any()
    step = np.full((10, 20), 1500.0)
    step[:, :10] = 700.0
    step[:, 10] = 1100.0  # a mixed pixel between the two surfaces
    marked = jump_edge_mask(step, 12.0)
    assert marked[:, 10].all() and marked[:, 11].all() and not marked[:, :10].any() and not marked[:, 12:].any()


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_jump_edge_mask_of_a_depth_image_is_the_numpy_one(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(seed)
    z = rng.choice([0.0, 700.0, 705.0, 760.0, 1500.0], size=(120, 160)) + rng.normal(0.0, 3.0, (120, 160))
    z[z < 100] = 0.0
    z.reshape(-1)[rng.choice(z.size, 300, replace=False)] = rng.choice([np.nan, np.inf, -np.inf, -5.0, -0.0], 300)
    compiled = jump_edge_mask(z, 12.0, 0.01)
    zeroed = jump_edge_mask(z, 12.0)
    pixels = rng.choice(z.size, 900, replace=False)
    np.testing.assert_array_equal(jump_edge_mask(z, 12.0, 0.01, pixels=pixels), compiled.reshape(-1)[pixels])
    monkeypatch.setattr(cleaning, "_COMPILED_EDGES", z.size + 1)  # the numpy code
    with np.errstate(invalid="ignore"):  # 0 * inf where there is no return
        np.testing.assert_array_equal(compiled, jump_edge_mask(z, 12.0, 0.01))
        np.testing.assert_array_equal(zeroed, jump_edge_mask(z, 12.0))
        np.testing.assert_array_equal(jump_edge_mask(z, 12.0, 0.01, pixels=pixels), compiled.reshape(-1)[pixels])
    assert compiled.any() and compiled.dtype == np.bool_
