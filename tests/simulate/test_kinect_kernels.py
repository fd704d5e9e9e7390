"""The compiled v2 Kinect loops give the bits of the element-wise numpy code they replaced."""

from __future__ import annotations

import math

import numpy as np

from softprop_data.simulate.kinect import KinectModel, _binomial_filter, _flying, kinect_depth
from softprop_data.simulate.kinect_kernels import moller_trumbore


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
