"""Registering views by ICP on a rendered box target, and the dataset-wide normalization."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from softprop_data.capture.depth import depth_to_points
from softprop_data.capture.registration import normalization_for, register_views, to_mm, to_normalized
from softprop_data.errors import ConversionError
from softprop_data.simulate.geometry import axis_angle, intrinsics_from_fov, look_at, rigid
from softprop_data.simulate.meshes import TriangleMesh
from softprop_data.simulate.render import FrameScene, KinectNoise, render_external

RESOLUTION = (320, 240)
INTRINSICS = intrinsics_from_fov(*RESOLUTION, 58.0)


def box(half: tuple[float, float, float]) -> TriangleMesh:
    """A closed box with unequal sides: seen at a corner, three non-parallel faces and no symmetry to slip into."""
    hx, hy, hz = half
    vertices = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]]
    faces += [[2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return TriangleMesh(vertices, np.array(faces, dtype=np.int32))


@functools.cache
def target_views() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Two Kinect-like views of the box's (-x, -y, +z) corner, 24 degrees apart: camera-frame clouds, T_world_view."""
    nothing = TriangleMesh(np.array([[0.0, 0.0, -1e5], [1.0, 0.0, -1e5], [0.0, 1.0, -1e5]]), np.array([[0, 1, 2]]))
    scene = FrameScene(box((200.0, 150.0, 120.0)), None, nothing, None, np.eye(4))
    corner = np.array([-1.0, -1.0, 1.0]) / np.sqrt(3.0)
    rng = np.random.default_rng(0)
    clouds, poses = {}, {}
    for name, azimuth in (("kinect0", -12.0), ("kinect1", 12.0)):
        eye = axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(azimuth)) @ corner * 900.0
        poses[name] = look_at(eye, np.zeros(3))
        render = render_external(scene, (200, 200, 200), INTRINSICS, RESOLUTION, poses[name], rng, KinectNoise(), 10**7)
        clouds[name] = depth_to_points(np.where(render.visibility, render.depth, 0), 1.0, INTRINSICS).points
    return clouds, poses


def perturbed(pose: np.ndarray, degrees: float, millimetres: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    delta = rigid(
        axis_angle(axis / np.linalg.norm(axis), np.radians(degrees)), shift / np.linalg.norm(shift) * millimetres
    )
    return np.asarray(pose @ delta)


def pose_error(found: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(camera position error mm, rotation error degrees)."""
    rotation = truth[:3, :3].T @ found[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(found[:3, 3] - truth[:3, 3])), float(angle)


@pytest.mark.parametrize(("degrees", "millimetres", "seed"), [(3.0, 25.0, 1), (5.0, 30.0, 2)])
def test_icp_recovers_the_true_extrinsics_of_a_view_from_a_rough_guess(
    degrees: float, millimetres: float, seed: int
) -> None:
    clouds, truth = target_views()
    guess = perturbed(truth["kinect1"], degrees, millimetres, seed)
    assert pose_error(guess, truth["kinect1"])[0] > 20.0
    registered = register_views(clouds, {"kinect0": truth["kinect0"], "kinect1": guess}, "kinect0")
    position, angle = pose_error(registered["kinect1"].T_world_view, truth["kinect1"])
    assert position < 2.0, f"{position:.2f} mm"
    assert angle < 0.3, f"{angle:.3f} degrees"
    assert registered["kinect1"].fitness > 0.9
    assert registered["kinect1"].rmse_mm < 4.0  # the Kinect noise at 0.9 m is about 1.7 mm
    assert registered["kinect1"].converged


def test_the_reference_view_keeps_its_initial_pose() -> None:
    clouds, truth = target_views()
    guess = perturbed(truth["kinect1"], 3.0, 25.0, 3)
    reference = register_views(clouds, {"kinect0": truth["kinect0"], "kinect1": guess}, "kinect0")["kinect0"]
    np.testing.assert_array_equal(reference.T_world_view, truth["kinect0"])
    assert (reference.fitness, reference.rmse_mm, reference.converged) == (1.0, 0.0, True)


def test_a_wildly_wrong_guess_raises_with_the_view_and_its_fitness() -> None:
    clouds, truth = target_views()
    guess = perturbed(truth["kinect1"], 60.0, 400.0, 0)
    with pytest.raises(
        ConversionError, match=r"view kinect1 .* fitness 0\.\d{3} \(below 0\.5\) with RMSE .*initial guess"
    ):
        register_views(clouds, {"kinect0": truth["kinect0"], "kinect1": guess}, "kinect0")


def test_a_guess_that_lets_icp_lock_onto_a_symmetry_of_the_box_raises() -> None:
    clouds, truth = target_views()
    guess = perturbed(truth["kinect1"], 30.0, 150.0, 1)  # ICP flips the view by 120 degrees, fitness 0.76
    with pytest.raises(ConversionError, match=r"view kinect1 .* turned the view by 1\d\d\.\d degrees .* fitness 0\.7"):
        register_views(clouds, {"kinect0": truth["kinect0"], "kinect1": guess}, "kinect0")


def test_icp_cut_short_by_the_iteration_limit_is_reported_as_not_converged() -> None:
    clouds, truth = target_views()
    guess = perturbed(truth["kinect1"], 5.0, 30.0, 2)
    registered = register_views(clouds, {"kinect0": truth["kinect0"], "kinect1": guess}, "kinect0", iterations=1)
    assert not registered["kinect1"].converged


def test_every_view_needs_a_cloud_and_an_initial_guess() -> None:
    clouds, truth = target_views()
    with pytest.raises(ConversionError, match=r"kinect1.*initial"):
        register_views(clouds, {"kinect0": truth["kinect0"]}, "kinect0")


def test_the_normalization_maps_every_cloud_into_the_unit_cube_in_one_pass() -> None:
    rng = np.random.default_rng(5)
    clouds = [rng.normal(size=(200, 3)) * [80.0, 40.0, 120.0] + [10.0, -300.0, 50.0] for _ in range(6)]
    center, scale = normalization_for(iter(clouds))
    everything = np.concatenate(clouds)
    low, high = everything.min(axis=0), everything.max(axis=0)
    np.testing.assert_allclose(center, (low + high) / 2.0)
    assert scale == pytest.approx(np.max(high - low) / 2.0 * 1.05)
    normalized = to_normalized(everything, center, scale)
    assert np.abs(normalized).max() == pytest.approx(1.0 / 1.05)
    np.testing.assert_allclose(to_mm(normalized, center, scale), everything)


def test_a_normalization_needs_at_least_one_point() -> None:
    with pytest.raises(ConversionError, match="no cloud"):
        normalization_for([np.zeros((0, 3)), np.full((2, 3), np.nan)])
