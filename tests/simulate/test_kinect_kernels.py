"""The compiled v2 Kinect loops give the bits of the element-wise numpy code they replaced; a view's cast finds the
triangles that casting every ray finds."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from softprop_data.simulate import render
from softprop_data.simulate.geometry import intrinsics_from_fov, look_at
from softprop_data.simulate.kinect import (
    KinectModel,
    _binomial_filter,
    _flying,
    dot_rows,
    exact_hits,
    kinect_depth,
    vertex_normals,
)
from softprop_data.simulate.kinect_kernels import moller_trumbore, towards
from softprop_data.simulate.meshes import TriangleMesh, sphere
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.render import FrameScene, _cast, camera_rays, render_internal
from softprop_data.simulate.render_exact import shade_view
from softprop_data.simulate.render_kernels import expose_view, hit_points
from softprop_data.simulate.simulator import Simulation

_MISS = 4294967295


def _numpy_moller_trumbore(v0, v1, v2, n0, n1, n2, d, o):  # type: ignore[no-untyped-def]
    """The numpy code before the kernel (components as columns; a scalar origin broadcasts the same)."""

    def cross(a, b):  # type: ignore[no-untyped-def]
        return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]

    def dot(a, b):  # type: ignore[no-untyped-def]
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def minus(a, b):  # type: ignore[no-untyped-def]
        return a[0] - b[0], a[1] - b[1], a[2] - b[2]

    e1, e2 = minus(v1, v0), minus(v2, v0)
    p = cross(d, e2)
    det = dot(e1, p)
    parallel = det == 0.0
    inverse = 1.0 / np.where(parallel, 1.0, det)
    s = minus(o, v0)
    q = cross(s, e1)
    t = np.where(parallel, 0.0, dot(e2, q) * inverse)
    u = dot(s, p) * inverse
    v = dot(d, q) * inverse
    w = 1.0 - u - v
    n = tuple(w * n0[a] + u * n1[a] + v * n2[a] for a in range(3))
    length = np.sqrt(dot(n, n))
    length = np.where(length > 0.0, length, 1.0)
    return t, np.column_stack([u, v]), np.column_stack([n[a] / length for a in range(3)]), parallel


def test_moller_trumbore_is_the_numpy_expressions_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(400, 3)) * 100.0
    normals = rng.normal(size=(400, 3))
    faces = rng.integers(0, 400, (700, 3))
    faces[0] = [5, 5, 6]  # degenerate: parallel to every ray
    count = 5000
    rays = np.sort(rng.choice(count + 100, count, replace=False))
    corners = faces[rng.integers(0, len(faces), count)]
    corners[:10] = faces[0]
    directions = rng.normal(size=(count + 100, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    for origins in (rng.normal(size=(count + 100, 3)) * 500.0, np.array([[1.5, -20.25, -800.0]])):
        out = (np.zeros(count + 100), np.zeros((count + 100, 2)), np.zeros((count + 100, 3)))
        parallel = moller_trumbore(rays, corners, vertices, normals, directions, origins, out)
        o = origins[0] if len(origins) == 1 else origins[rays]
        expected = _numpy_moller_trumbore(
            *(tuple(vertices[corners[:, k], a] for a in range(3)) for k in range(3)),
            *(tuple(normals[corners[:, k], a] for a in range(3)) for k in range(3)),
            tuple(directions[rays, a] for a in range(3)),
            tuple(o[a] if o.ndim == 1 else o[:, a] for a in range(3)),
        )
        assert parallel[:10].all()
        for found, wanted in zip((out[0][rays], out[1][rays], out[2][rays], parallel), expected, strict=True):
            np.testing.assert_array_equal(found, wanted)


def _numpy_kinect_depth(z_true, facing, hit, shadowed, resolution, rng, model):  # type: ignore[no-untyped-def]
    """kinect_depth before the kernels, its flying pixels and binomial filter as numpy code."""
    width, height = resolution
    count = width * height
    z2, hit2 = z_true.reshape(height, width), hit.reshape(height, width)
    best = np.zeros_like(z2)
    padded, padded_hit = np.pad(z2, 1, mode="edge"), np.pad(hit2, 1, mode="edge")
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        neighbour = padded[1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width]
        both = hit2 & padded_hit[1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width]
        jump = np.where(both, neighbour - z2, 0.0)
        best = np.where(np.abs(jump) > np.abs(best) + 1e-6, jump, best)
    edge = np.abs(best) > np.maximum(model.flying_min_jump_mm, model.flying_jump * z2)
    jump = np.where(edge, best, 0.0).reshape(-1)
    mix = rng.random(count)
    flies = rng.random(count) < model.flying_share
    z = z_true + np.where(flies, mix * jump, 0.0)
    order = model.correlation_order
    weights = [float(math.comb(order, k)) for k in range(order + 1)]
    gain = math.sqrt(sum(w * w for w in weights)) / 2.0**order
    out = rng.standard_normal((height, width))
    for axis in (0, 1):
        padded = np.pad(
            out, [(order // 2, order - order // 2) if a == axis else (0, 0) for a in (0, 1)], mode="reflect"
        )
        size = out.shape[axis]
        total = np.zeros_like(out)
        for k, weight in enumerate(weights):
            total += weight * (padded[k : k + size] if axis == 0 else padded[:, k : k + size])
        out = total / (2.0**order * gain)
    correlated = out.reshape(-1)
    white = rng.standard_normal(count)
    share = min(max(model.correlated_share, 0.0), 1.0)
    unit = math.sqrt(share) * correlated + math.sqrt(1.0 - share) * white
    theta = np.arccos(np.clip(facing, 0.0, 1.0))
    grazing = theta**2 / np.maximum(np.pi / 2.0 - theta, 1e-3) ** 2
    sigma = (
        model.axial_base_mm
        + model.axial_quadratic * (z - model.axial_offset_mm) ** 2
        + model.angle_sigma_mm / np.sqrt(np.maximum(z, 1.0) / 1000.0) * grazing
    )
    z_noisy = z + sigma * unit
    disparity = np.round(model.disparity_constant / np.where(z_noisy > 0.0, z_noisy, np.inf))
    z_quantised = model.disparity_constant / np.where(disparity > 0.0, disparity, np.inf)
    valid = hit & ~shadowed & (facing > model.grazing_cos) & (rng.random(count) > model.dropout)
    valid &= (disparity > 0.0) & (z_quantised < model.max_range_mm)
    return np.where(valid, np.round(z_quantised), 0.0).astype(np.uint16), valid


def test_the_kinect_noise_is_the_numpy_code_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    width, height = 64, 48
    count = width * height
    z_true = np.where(rng.random(count) < 0.8, 600.0 + 900.0 * rng.random(count), 0.0)
    z_true[::7] += 300.0  # depth edges
    hit = z_true > 0.0
    facing = np.where(hit, rng.random(count), 0.0)
    facing[:20] = [0.0, 1.0, 1e-9, 1.0 - 1e-12] * 5
    shadowed = rng.random(count) < 0.05
    for model in (KinectModel(), KinectModel(correlation_order=4, correlated_share=0.3, flying_share=1.0)):
        found = kinect_depth(z_true, facing, hit, shadowed, (width, height), np.random.default_rng(5), model)
        expected = _numpy_kinect_depth(z_true, facing, hit, shadowed, (width, height), np.random.default_rng(5), model)
        np.testing.assert_array_equal(found[0], expected[0])
        np.testing.assert_array_equal(found[1], expected[1])
    field = rng.standard_normal((30, 40))
    assert _binomial_filter(field, 0) is field
    flying = _flying(z_true.reshape(height, width), hit.reshape(height, width), KinectModel())
    assert flying.shape == (height, width)


def _preset_scenes(name: str, times: tuple[float, ...]) -> tuple[Simulation, list[Any]]:
    simulation = Simulation(PRESETS[name].config(0.02))
    signals = simulation._signals(0)
    return simulation, [simulation._scene(0, time_s, signals) for time_s in times]


def _numpy_render_internal(scene, colors, cameras, rng, light_range_mm):  # type: ignore[no-untyped-def]
    """render_internal(exact=True) before its shading and exposure were compiled."""
    rays = [camera_rays(intrinsics, width, height, pose) for intrinsics, (width, height), pose in cameras]
    origins = np.concatenate([ray[0] for ray in rays])
    directions = np.concatenate([ray[1] for ray in rays])
    ray_z = np.concatenate([ray[2] for ray in rays])
    hits = exact_hits(scene.meshes[:1], scene.cast_inside(origins, directions), origins, directions)
    hit = hits["geometry_ids"] == 0
    faces = scene.body.faces
    image = np.zeros((len(origins), 3))
    corners = faces[hits["primitive_ids"][hit]]
    uvs = hits["primitive_uvs"][hit]
    u, v = uvs[:, 0:1].astype(np.float64), uvs[:, 1:2].astype(np.float64)
    values = colors.astype(np.float64)
    albedo = values[corners[:, 0]] * (1.0 - u - v) + values[corners[:, 1]] * u + values[corners[:, 2]] * v
    facing = np.abs(dot_rows(hits["primitive_normals"][hit], directions[hit]))
    distance = hits["t_hit"][hit]
    light = (0.35 + 0.65 * facing) / (1.0 + (distance / light_range_mm) ** 2) * ray_z[hit]
    image[hit] = albedo * light[:, None] * 1.6
    images = []
    start = 0
    for _, (width, height), _ in cameras:
        block = image[start : start + width * height] * rng.normal(1.0, 0.02)
        shot = np.sqrt(np.maximum(block, 0.0) / 32.0)
        block += rng.normal(0.0, 1.0, block.shape) * (1.0 + shot)
        images.append(np.clip(block, 0.0, 255.0).astype(np.uint8).reshape(height, width, 3))
        start += width * height
    return images


@pytest.mark.parametrize("preset", ["toy-v2", "balloon-v2"])
def test_the_internal_cameras_shading_and_exposure_are_the_numpy_code_bit_for_bit(preset: str) -> None:
    simulation, scenes = _preset_scenes(preset, (0.0, 1.3, 2.9))
    light = simulation.body.size_mm
    for scene in scenes:
        poses = scene.cameras or tuple(camera.pose for camera in simulation.cameras)
        specs = [
            (camera.intrinsics, camera.resolution, pose) for camera, pose in zip(simulation.cameras, poses, strict=True)
        ]
        colors = simulation.body.inner_colors
        found = render_internal(scene.frame, colors, specs, np.random.default_rng(4), light, exact=True)
        expected = _numpy_render_internal(scene.frame, colors, specs, np.random.default_rng(4), light)
        for image, wanted in zip(found, expected, strict=True):
            assert image.dtype == np.uint8 and image.flags.c_contiguous
            np.testing.assert_array_equal(image, wanted)


def _same_triangles(scene: FrameScene, view: Any, body_view: npt.NDArray[np.float64]) -> int:
    """cast_view against a cast of every ray: the same triangle for every ray; how many rays miss."""
    origins, directions, _ = camera_rays(view[0], *view[1], body_view)
    full = scene.cast(origins, directions)
    found = scene.cast_view(origins, directions, view[0], view[1], body_view)
    for key in ("geometry_ids", "primitive_ids"):
        assert found[key].dtype == full[key].dtype
        np.testing.assert_array_equal(found[key], full[key])
    return int(np.count_nonzero(full["geometry_ids"] == _MISS))


@pytest.mark.parametrize("preset", ["toy-v2", "balloon-v2", "finger-v2"])
def test_a_views_cast_finds_the_triangles_that_casting_every_ray_finds(preset: str) -> None:
    """cast_view casts only the rays that may meet more than the curtain and decides the rest itself."""
    simulation, scenes = _preset_scenes(preset, (0.0, 0.7, 1.9, 3.1))
    for scene in scenes:
        for view in simulation.views:
            body_view = np.linalg.inv(scene.frame.world_body) @ view.extrinsics
            _same_triangles(scene.frame, (view.intrinsics, view.resolution), body_view)


def test_a_views_cast_is_exact_where_rays_miss_cross_the_curtains_diagonal_or_start_behind_a_mesh(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    body = sphere(120.0, rings=12, segments=16)
    half = 400.0
    curtain = TriangleMesh(
        np.array([[-half, -half, 900.0], [half, -half, 900.0], [half, half, 900.0], [-half, half, 900.0]]),
        np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32),
    )
    scene = FrameScene(body, None, curtain, None, np.eye(4))
    view = (intrinsics_from_fov(96, 72, 70.0), (96, 72))
    away = look_at(np.array([0.0, 0.0, -700.0]), np.array([300.0, 200.0, 900.0]))  # part of the view misses
    assert _same_triangles(scene, view, away) > 0
    inside = look_at(np.array([0.0, 0.0, 0.0]), np.array([0.0, 10.0, 900.0]))  # the body around the camera
    assert _same_triangles(scene, view, inside) == 0
    cast = []
    monkeypatch.setattr(render, "_cast", lambda bvh, o, d: cast.append(len(o)) or _cast(bvh, o, d))
    for centre in (np.array([0.0, 0.0, -600.0]), np.array([-150.0, 260.0, -500.0])):
        cast.clear()
        _same_triangles(scene, view, look_at(centre, np.array([5.0, -3.0, 900.0])))
        assert cast[0] == 96 * 72 and 0 < cast[1] < 96 * 72 / 2  # every ray, then the view's few


def _numpy_vertex_normals(mesh: TriangleMesh) -> npt.NDArray[np.float64]:
    """kinect.vertex_normals before its loop was compiled."""
    columns = tuple(np.ascontiguousarray(np.asarray(mesh.vertices, dtype=np.float64)[:, a]) for a in range(3))
    v0, v1, v2 = (tuple(column[mesh.faces[:, k]] for column in columns) for k in range(3))
    a = (v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2])
    b = (v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2])
    face = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    count = len(mesh.vertices)
    total = np.zeros((count, 3))
    for k in range(3):
        for axis in range(3):
            total[:, axis] += np.bincount(mesh.faces[:, k], weights=face[axis], minlength=count)
    length = np.sqrt(dot_rows(total, total))
    return np.asarray(total / np.where(length > 0.0, length, 1.0)[:, None])


def test_vertex_normals_are_the_numpy_code_bit_for_bit() -> None:
    rng = np.random.default_rng(8)
    _, scenes = _preset_scenes("toy-v2", (0.4,))
    meshes = [*scenes[0].frame.meshes, sphere(40.0, rings=7, segments=9)]
    loose = TriangleMesh(rng.normal(size=(60, 3)) * 50.0, rng.integers(0, 50, (90, 3)).astype(np.int32))
    for mesh in [*meshes, loose]:  # the loose mesh: unused vertices (zero normals) and degenerate faces
        np.testing.assert_array_equal(vertex_normals(mesh), _numpy_vertex_normals(mesh))


@pytest.mark.parametrize("preset", ["toy-v2", "balloon-v2", "finger-v2"])
def test_a_views_shading_is_the_numpy_code_bit_for_bit(preset: str) -> None:
    simulation, scenes = _preset_scenes(preset, (0.0, 1.1, 2.6))
    view = simulation.views[0]
    for scene in scenes:
        frame = scene.frame
        body_view = np.linalg.inv(frame.world_body) @ view.extrinsics
        origins, directions, _ = camera_rays(view.intrinsics, *view.resolution, body_view)
        hits = exact_hits(frame.meshes, frame.cast(origins, directions), origins, directions)
        geometry = hits["geometry_ids"].astype(np.int64)
        geometry[hits["geometry_ids"] == _MISS] = -1
        geometry[::97] = -1  # a few misses
        distance = np.where(geometry >= 0, hits["t_hit"], 0.0)
        facing = np.abs(dot_rows(hits["primitive_normals"], directions))
        outer = simulation.body.outer_color
        palette = np.array([[25.0, 25.0, 25.0], outer, render.CURTAIN_GREEN, render.GLOVE_BLUE])
        rays = (geometry, facing, origins, directions, distance, hits["primitive_ids"], 1.0 / view.intrinsics[0, 0])
        found = shade_view(frame, palette, *rays)
        expected = render._shade(frame, outer, *rays)  # the numpy shading, which v1's views still take
        assert found.dtype == np.float32
        np.testing.assert_array_equal(found, expected)


def test_the_shadow_rays_hit_points_and_view_colours_are_the_numpy_code_bit_for_bit() -> None:
    rng = np.random.default_rng(12)
    directions = rng.normal(size=(500, 3))
    t = rng.uniform(0.0, 3000.0, 500)
    rays = np.sort(rng.choice(500, 300, replace=False))
    origin = rng.normal(size=3) * 100.0
    points = hit_points(origin, directions, t, rays)
    np.testing.assert_array_equal(points, np.broadcast_to(origin, (500, 3))[rays] + directions[rays] * t[rays, None])
    projector = rng.normal(size=3) * 50.0
    points[:3] = projector  # zero lengths
    lengths, unit = towards(points, projector)
    offsets = points - projector
    expected = np.sqrt(dot_rows(offsets, offsets))
    np.testing.assert_array_equal(lengths, expected)
    np.testing.assert_array_equal(unit, offsets / np.where(expected > 0.0, expected, 1.0)[:, None])
    color = (rng.uniform(-20.0, 280.0, (400, 3))).astype(np.float32)
    noise = rng.standard_normal((400, 1), dtype=np.float32) * np.float32(30.0)
    wanted = color + noise * np.float32(2.0)
    np.testing.assert_array_equal(expose_view(color, noise), np.clip(wanted, 0.0, 255.0).astype(np.uint8))
