"""The v2 Kinect (simulate/kinect.py): flying pixels, IR shadow, correlated noise, disparity steps, and
renders that do not depend on the few-ulp differences of Embree's distances between CPUs."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from softprop_data.records.dataset import PixelClass
from softprop_data.simulate import render
from softprop_data.simulate.bodies import TagSpec
from softprop_data.simulate.geometry import intrinsics_from_fov
from softprop_data.simulate.kinect import KinectModel, exact_hits
from softprop_data.simulate.meshes import TriangleMesh, sphere
from softprop_data.simulate.render import FrameScene, KinectNoise, render_external, render_internal

RESOLUTION = (80, 60)
INTRINSICS = intrinsics_from_fov(*RESOLUTION, 58.0)
FOCAL = float(INTRINSICS[0, 0])
QUIET = KinectModel(flying_share=0.0, dropout=0.0)


def quad(half: float, z: float) -> TriangleMesh:
    """A square facing the camera (which sits at the origin looking down +z), at depth ``z``."""
    vertices = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))


def box(half: float, centre_z: float) -> TriangleMesh:
    """A cube with its own four corners per face, so that every face is flat in its normals too."""
    corners = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    vertices = np.concatenate([corners[quad] for quad in quads]) + np.array([0.0, 0.0, centre_z])
    faces = np.concatenate([np.array([[0, 1, 2], [0, 2, 3]]) + 4 * index for index in range(len(quads))])
    return TriangleMesh(vertices, faces.astype(np.int32))


def capture(body: TriangleMesh, kinect: KinectModel | None, seed: int = 0, wall_z: float = 1500.0) -> Any:
    scene = FrameScene(body, None, quad(5000.0, wall_z), None, np.eye(4))
    rng = np.random.default_rng(seed)
    return render_external(
        scene, (200, 180, 160), INTRINSICS, RESOLUTION, np.eye(4), rng, KinectNoise(), 10**6, True, kinect
    )


def test_depth_edges_return_mixed_depths_between_the_surfaces_in_v2_only() -> None:
    body = box(100.0, 800.0)  # front face at z = 700, wall at 1500
    v1 = capture(body, None).depth
    flying = capture(body, KinectModel()).depth
    between = (flying > 760) & (flying < 1400)
    assert between.sum() >= 5
    for row, column in zip(*np.nonzero(between), strict=True):  # only at the box's silhouette
        assert np.ptp(v1[max(row - 1, 0) : row + 2, max(column - 1, 0) : column + 2]) > 500
    for depth in (v1, capture(body, dataclasses.replace(KinectModel(), flying_share=0.0)).depth):
        assert not ((depth > 760) & (depth < 1400)).any()


def test_v2_clouds_keep_no_flying_pixel_that_left_the_surface_though_the_depth_image_does() -> None:
    resolution = (160, 120)  # the outlier removal needs a silhouette that is a small share of the view
    intrinsics = intrinsics_from_fov(*resolution, 58.0)
    scene = FrameScene(box(100.0, 800.0), None, quad(5000.0, 1500.0), None, np.eye(4))  # box z 700-900, wall 1500
    kinect = dataclasses.replace(QUIET, flying_share=1.0)
    rng = np.random.default_rng(0)
    raw = render_external(
        scene, (200, 180, 160), intrinsics, resolution, np.eye(4), rng, KinectNoise(), 10**6, True, kinect
    )
    mixed = (raw.depth > 950) & (raw.depth < 1450) & (raw.pixel_class != PixelClass.BACKGROUND)
    assert mixed.sum() >= 30  # box pixels whose depth flew far behind the box
    assert raw.points_body[:, 2].max() < 950.0  # none of them in its cloud
    assert np.all(raw.pixel_class[mixed] == PixelClass.UNKNOWN)  # nothing was measured there
    face = (raw.depth > 0) & (raw.depth < 720)
    assert np.sum(raw.points_body[:, 2] < 720) > 0.85 * face.sum()  # the face's own points stay, but for its rim
    assert np.array_equal(raw.visibility, raw.pixel_class == PixelClass.BODY)


def _tagged_box(kinect: KinectModel | None) -> Any:
    facing_camera = np.diag([1.0, -1.0, -1.0, 1.0])  # the tag's z (out of it) towards the camera
    facing_camera[:3, 3] = [0.0, 0.0, 690.0]  # a rigid plate 10 mm in front of the box
    tags = TagSpec("tag36h11", 48.0, {0: facing_camera})
    scene = FrameScene(box(100.0, 800.0), None, quad(5000.0, 1500.0), tags, np.eye(4))
    rng = np.random.default_rng(0)
    return render_external(
        scene, (200, 180, 160), INTRINSICS, RESOLUTION, np.eye(4), rng, KinectNoise(), 10**6, True, kinect
    )


def test_v2_leaves_the_tag_plates_out_of_the_cloud_and_classes_them_occluder_where_v1_keeps_them_as_body() -> None:
    v1, v2 = _tagged_box(None), _tagged_box(QUIET)
    plate = v2.pixel_class == PixelClass.OCCLUDER
    assert plate.sum() >= 20 and abs(np.median(v2.depth[plate]) - 690.0) < 3.0
    assert np.all(v1.pixel_class[plate] == PixelClass.BODY) and not np.any(v1.pixel_class == PixelClass.OCCLUDER)
    assert v1.visibility[plate].mean() > 0.9 and not v2.visibility[plate].any()
    assert np.sum(v1.points_body[:, 2] < 695.0) >= 20 and np.mean(v2.points_body[:, 2] < 695.0) < 0.005


def test_the_projector_shadow_is_a_band_on_the_far_side_from_the_projector_as_wide_as_the_baseline_says() -> None:
    body = box(100.0, 800.0)
    depth = capture(body, QUIET).depth
    row = depth[RESOLUTION[1] // 2]
    inside = np.flatnonzero((row > 0) & (row < 800))  # the box's front face
    left, right = inside.min(), inside.max()
    expected = FOCAL * 75.0 * (1.0 / 700.0 - 1.0 / 1500.0)  # disparity between the edge and the wall
    shadow_left = int(np.sum(row[:left] == 0))
    assert abs(shadow_left - expected) <= 1.5
    assert np.all(row[right + 1 :] > 0)  # the projector sits to the camera's right: no shadow there
    centred = capture(body, dataclasses.replace(QUIET, projector_offset_mm=(0.0, 0.0, 0.0))).depth
    assert np.all(centred > 0)


def _residuals(z: float, seed: int) -> npt.NDArray[np.float64]:
    depth = capture(quad(5000.0, z), QUIET, seed=seed, wall_z=z + 1000.0).depth.astype(np.float64)
    assert np.all(depth > 0)
    return np.asarray(depth - z)


def test_noise_is_spatially_correlated_and_grows_with_z_squared_and_depth_lies_on_disparity_steps() -> None:
    model = QUIET
    near, far = _residuals(1000.0, 1), _residuals(2500.0, 2)
    for z, residual in ((1000.0, near), (2500.0, far)):
        sigma = model.axial_base_mm + model.axial_quadratic * (z - model.axial_offset_mm) ** 2
        step = z**2 / model.disparity_constant
        expected = np.sqrt(sigma**2 + step**2 / 12.0)
        assert 0.75 * expected < residual.std() < 1.25 * expected
        values = (residual + z).astype(np.int64)
        steps = np.round(model.disparity_constant / values)
        np.testing.assert_array_equal(np.round(model.disparity_constant / steps), values)
    lag = np.corrcoef(near[:, :-1].reshape(-1), near[:, 1:].reshape(-1))[0, 1]
    assert lag > 0.3
    v1 = capture(quad(5000.0, 1000.0), None, seed=1, wall_z=2000.0).depth.astype(np.float64) - 1000.0
    assert abs(np.corrcoef(v1[:, :-1].reshape(-1), v1[:, 1:].reshape(-1))[0, 1]) < 0.15


def test_recomputed_hits_agree_with_embree_to_float32_precision() -> None:
    mesh = sphere(200.0, 24, 32)
    scene = FrameScene(mesh, None, quad(5000.0, 3000.0), None, np.eye(4))
    origins, directions, _ = render.camera_rays(INTRINSICS, *RESOLUTION, _pose(-900.0))
    hits = scene.cast(origins, directions)
    exact = exact_hits(scene.meshes, hits, origins, directions)
    hit = hits["geometry_ids"] != 4294967295
    assert hit.sum() > 1000
    np.testing.assert_allclose(exact["t_hit"][hit], hits["t_hit"][hit], rtol=1e-5)
    np.testing.assert_allclose(exact["primitive_uvs"][hit], hits["primitive_uvs"][hit], atol=1e-4)
    cosine = np.abs(np.sum(exact["primitive_normals"][hit] * hits["primitive_normals"][hit], axis=1))
    assert np.all(cosine > np.cos(np.radians(10.0)))  # smooth normals, within a facet's angle of the face's


def test_a_ray_through_a_shared_edge_gives_the_same_surface_whichever_triangle_is_reported() -> None:
    folded = TriangleMesh(
        np.array([[-100.0, -100.0, 900.0], [100.0, -100.0, 1000.0], [100.0, 100.0, 900.0], [-100.0, 100.0, 1000.0]]),
        np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32),  # a fold along the diagonal 0-2
    )
    point = np.array([[30.0, 30.0, 900.0]])  # on the shared edge
    direction = point / np.linalg.norm(point)
    origin = np.zeros((1, 3))
    results = [
        exact_hits(
            [folded],
            {"geometry_ids": np.array([0], np.uint32), "primitive_ids": np.array([p], np.uint32)},
            origin,
            direction,
        )
        for p in (0, 1)
    ]
    np.testing.assert_allclose(results[0]["t_hit"], results[1]["t_hit"], rtol=1e-14)
    np.testing.assert_allclose(results[0]["primitive_normals"], results[1]["primitive_normals"], atol=1e-14)
    np.testing.assert_allclose(results[0]["t_hit"] * direction, point, atol=1e-9)


def _pose(z: float) -> npt.NDArray[np.float64]:
    pose = np.eye(4)
    pose[2, 3] = z
    return pose


def _perturb(scale: float) -> Any:
    """A stand-in for another CPU's Embree: ``t_hit``, uvs and normals moved by ``scale`` (relative)."""
    original = render._cast

    def cast(scene: Any, origins: Any, directions: Any) -> dict[str, npt.NDArray[Any]]:
        hits = original(scene, origins, directions)
        rng = np.random.default_rng(99)
        for key in ("t_hit", "primitive_uvs", "primitive_normals"):
            value = hits[key]
            jitter = rng.integers(-4, 5, value.shape).astype(np.float32) * np.float32(scale)
            hits[key] = (value * (1 + jitter)).astype(np.float32)
        return hits

    return cast


@pytest.mark.parametrize("scale", [2.0**-23, 1e-3], ids=["a few ulp", "a thousandth"])
def test_v2_renders_do_not_change_when_embree_distances_and_barycentrics_move(
    monkeypatch: pytest.MonkeyPatch, scale: float
) -> None:
    body = box(100.0, 800.0)
    colors = np.random.default_rng(3).integers(0, 255, (len(body.vertices), 3)).astype(np.uint8)
    camera: list[tuple[npt.NDArray[np.floating[Any]], tuple[int, int], npt.NDArray[np.floating[Any]]]]
    camera = [(intrinsics_from_fov(24, 24, 90.0), (24, 24), _pose(800.0))]

    def run(kinect: KinectModel | None) -> list[npt.NDArray[Any]]:
        shot = capture(body, kinect, seed=5)
        scene = FrameScene(body, None, quad(5000.0, 1500.0), None, np.eye(4))
        inner = render_internal(scene, colors, camera, np.random.default_rng(6), 200.0, exact=kinect is not None)
        return [shot.depth, shot.color, shot.pixel_class, shot.points_body, shot.point_colors, *inner]

    before_v2, before_v1 = run(KinectModel()), run(None)
    monkeypatch.setattr(render, "_cast", _perturb(scale))
    after_v2, after_v1 = run(KinectModel()), run(None)
    for before, after in zip(before_v2, after_v2, strict=True):
        np.testing.assert_array_equal(before, after)
    if scale > 1e-4:  # the perturbation is real: v1, which reads Embree's distances, moves
        assert not all(np.array_equal(a, b) for a, b in zip(before_v1, after_v1, strict=True))


CROSS_CPU_SCRIPT = """
import hashlib, json
import numpy as np
from softprop_data.simulate.geometry import intrinsics_from_fov, look_at
from softprop_data.simulate.meshes import TriangleMesh, sphere
from softprop_data.simulate.render import FrameScene, KinectModel, KinectNoise, render_external, render_internal

body = sphere(150.0, 20, 28)
hand = TriangleMesh(sphere(40.0, 8, 12).vertices + [60.0, -40.0, -170.0], sphere(40.0, 8, 12).faces)
wall = TriangleMesh(np.array([[-5e3, -5e3, 700.0], [5e3, -5e3, 700.0], [5e3, 5e3, 700.0], [-5e3, 5e3, 700.0]]),
                    np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))
scene = FrameScene(body, hand, wall, None, np.eye(4))
colors = np.random.default_rng(0).integers(0, 256, (len(body.vertices), 3)).astype(np.uint8)
view = look_at(np.array([0.0, 0.0, -800.0]), np.zeros(3), np.array([0.0, -1.0, 0.0]))
inner = [(intrinsics_from_fov(24, 24, 100.0), (24, 24), np.eye(4))]
out = {}
for name, kinect in (("v1", None), ("v2", KinectModel())):
    shot = render_external(scene, (200, 180, 160), intrinsics_from_fov(96, 72, 58.0), (96, 72), view,
                           np.random.default_rng(1), KinectNoise(), 10**6, True, kinect)
    images = render_internal(scene, colors, inner, np.random.default_rng(2), 150.0, exact=kinect is not None)
    for key, value in (("depth", shot.depth), ("color", shot.color), ("class", shot.pixel_class),
                       ("points", shot.points_body), ("internal", images[0])):
        out[name + " " + key] = hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()
print(json.dumps(out))
"""


@pytest.mark.skipif(
    not os.environ.get("SOFTPROP_CROSS_CPU") or shutil.which("qemu-x86_64") is None,
    reason="opt-in (SOFTPROP_CROSS_CPU=1, needs qemu-x86_64): about a minute per emulated CPU",
)
@pytest.mark.parametrize("cpu", ["Haswell-v4", "SandyBridge-v2"])
def test_v2_renders_are_the_same_bytes_on_an_emulated_cpu_with_other_simd_kernels(cpu: str) -> None:
    """The real thing the few-ulp test stands in for: Embree, numpy and OpenBLAS pick other kernels."""
    environment = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *site.getsitepackages()]),
    }
    command = [getattr(sys, "_base_executable", sys.executable), "-c", CROSS_CPU_SCRIPT]
    native = json.loads(subprocess.run(command, env=environment, capture_output=True, check=True, text=True).stdout)
    emulated = subprocess.run(["qemu-x86_64", "-cpu", cpu, *command], env=environment, capture_output=True, text=True)
    assert emulated.returncode == 0, emulated.stderr[-2000:]
    other = json.loads(emulated.stdout)
    assert {key: value for key, value in other.items() if key.startswith("v2")} == {
        key: value for key, value in native.items() if key.startswith("v2")
    }


PRESET_SCRIPT = """
import hashlib, json, sys
import h5py, numpy as np
from softprop_data.format.reader import open_dataset
from softprop_data.simulate import simulate
from softprop_data.simulate.presets import PRESETS

path = sys.argv[2]
simulate(PRESETS[sys.argv[1]].config(0.001), path, overwrite=True)
with open_dataset(path) as dataset:
    fingerprint = dataset.fingerprint
arrays, poses = {}, {}
with h5py.File(path, "r") as file:
    def put(name, item):
        if isinstance(item, h5py.Dataset) and item.dtype.kind != "O":
            if name.endswith("pose/matrix"):
                poses[name] = item[()].reshape(-1).tolist()
            else:
                arrays[name] = hashlib.sha256(np.ascontiguousarray(item[()]).tobytes()).hexdigest()
    file.visititems(put)
print(json.dumps({"fingerprint": fingerprint, "arrays": arrays, "poses": poses}))
"""
CROSS_CPU_PRESETS = ("toy-v3", "balloon-v3", "finger-v3", "toy-v2")


@pytest.mark.skipif(
    not os.environ.get("SOFTPROP_CROSS_CPU") or shutil.which("qemu-x86_64") is None,
    reason="opt-in (SOFTPROP_CROSS_CPU=1, needs qemu-x86_64): several minutes per preset and emulated CPU",
)
@pytest.mark.parametrize("cpu", ["Haswell-v4", "SandyBridge-v2"])
@pytest.mark.parametrize("preset", CROSS_CPU_PRESETS)
def test_a_scaled_v3_or_v2_preset_has_the_same_content_on_an_emulated_cpu(
    preset: str, cpu: str, tmp_path: Path
) -> None:
    """``simulate --preset`` end to end (one frame a session, full rendering size) under another CPU model's SIMD
    kernels: the same fingerprint and every array (truth, pixel classes, clouds, images) the same. The float64 body
    poses of v2 differ in their last bits (numpy's SIMD tanh, sin and cos, and BLAS, feed the held toy's pose);
    v3 rounds them (``portable_poses``), so its poses are the same too."""
    environment = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *site.getsitepackages()]),
        "SOURCE_DATE_EPOCH": "1700000000",
    }
    command = [getattr(sys, "_base_executable", sys.executable), "-c", PRESET_SCRIPT, preset]
    native_run = [*command, str(tmp_path / "native.h5")]
    native = json.loads(subprocess.run(native_run, env=environment, capture_output=True, check=True, text=True).stdout)
    emulated_run = ["qemu-x86_64", "-cpu", cpu, *command, str(tmp_path / "emulated.h5")]
    emulated = subprocess.run(emulated_run, env=environment, capture_output=True, text=True)
    assert emulated.returncode == 0, emulated.stderr[-2000:]
    other = json.loads(emulated.stdout)
    assert other["fingerprint"] == native["fingerprint"]
    assert other["arrays"] == native["arrays"]
    if preset.endswith("-v3"):
        assert other["poses"] == native["poses"]
    for name, matrix in native["poses"].items():
        np.testing.assert_allclose(other["poses"][name], matrix, rtol=0.0, atol=1e-12)
