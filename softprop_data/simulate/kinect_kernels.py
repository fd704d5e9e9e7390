"""Compiled loops of the v2 Kinect (:mod:`softprop_data.simulate.kinect`): Moller-Trumbore, vertex normals, the
projector's rays, the flying-pixel jumps, the binomial filter's passes and the noise-to-depth arithmetic, one loop
each (the renderer's own: :mod:`softprop_data.simulate.render_kernels`).

Each is the very float64 expressions of the element-wise numpy code it replaced, operation for operation
and in the same order: additions, subtractions, multiplications, divisions, square roots and rounding to
the nearest even integer, each IEEE-rounded, so the bits are those of the numpy code on every CPU (no
transcendental function: the arccos stays numpy's). Compiled without ``fastmath`` (no reassociation, no
contraction of a multiplication and an addition into an FMA), which the golden tests and the emulated-CPU
tests check.

Imported on first use (numba takes a moment to import); compiled once per machine and CPU, then cached
(``cache=True``: beside this file in ``__pycache__``, or numba's user cache where that is not writable).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._numba import exact_jit

__all__ = [
    "binomial_pass",
    "flying_jumps",
    "moller_trumbore",
    "moller_trumbore_faces",
    "noisy_depth",
    "towards",
    "vertex_normals",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@exact_jit
def _moller_trumbore(
    rays: npt.NDArray[np.int64],
    faces: npt.NDArray[np.int64],
    primitive: npt.NDArray[np.int64],
    vertices: FloatArray,
    normals: FloatArray,
    directions: FloatArray,
    origins: FloatArray,
    surface: bool,
    t_out: FloatArray,
    uv_out: FloatArray,
    normal_out: FloatArray,
    parallel: npt.NDArray[np.bool_],
) -> None:
    one_origin = origins.shape[0] == 1
    for r in range(rays.shape[0]):
        ray = rays[r]
        face = primitive[ray]
        a = faces[face, 0]
        b = faces[face, 1]
        c = faces[face, 2]
        v0x = vertices[a, 0]
        v0y = vertices[a, 1]
        v0z = vertices[a, 2]
        e1x = vertices[b, 0] - v0x
        e1y = vertices[b, 1] - v0y
        e1z = vertices[b, 2] - v0z
        e2x = vertices[c, 0] - v0x
        e2y = vertices[c, 1] - v0y
        e2z = vertices[c, 2] - v0z
        dx = directions[ray, 0]
        dy = directions[ray, 1]
        dz = directions[ray, 2]
        o = 0 if one_origin else ray
        px = dy * e2z - dz * e2y
        py = dz * e2x - dx * e2z
        pz = dx * e2y - dy * e2x
        det = e1x * px + e1y * py + e1z * pz
        flat = det == 0.0
        inverse = 1.0 / (1.0 if flat else det)
        sx = origins[o, 0] - v0x
        sy = origins[o, 1] - v0y
        sz = origins[o, 2] - v0z
        qx = sy * e1z - sz * e1y
        qy = sz * e1x - sx * e1z
        qz = sx * e1y - sy * e1x
        parallel[r] = flat
        t_out[ray] = 0.0 if flat else (e2x * qx + e2y * qy + e2z * qz) * inverse
        if not surface:
            continue
        u = (sx * px + sy * py + sz * pz) * inverse
        v = (dx * qx + dy * qy + dz * qz) * inverse
        uv_out[ray, 0] = u
        uv_out[ray, 1] = v
        w = 1.0 - u - v
        nx = w * normals[a, 0] + u * normals[b, 0] + v * normals[c, 0]
        ny = w * normals[a, 1] + u * normals[b, 1] + v * normals[c, 1]
        nz = w * normals[a, 2] + u * normals[b, 2] + v * normals[c, 2]
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not length > 0.0:
            length = 1.0
        normal_out[ray, 0] = nx / length
        normal_out[ray, 1] = ny / length
        normal_out[ray, 2] = nz / length


def moller_trumbore(
    rays: npt.NDArray[Any],
    corners: npt.NDArray[Any],
    vertices: npt.NDArray[Any],
    normals: npt.NDArray[Any] | None,
    directions: FloatArray,
    origins: FloatArray,
    out: tuple[npt.NDArray[Any], npt.NDArray[Any], npt.NDArray[Any]],
) -> BoolArray:
    """``rays`` (indices into ``directions``, ``origins`` and the ``out`` arrays t (N,), uv (N, 2), normal (N, 3))
    against their triangles (``corners``, (n, 3) vertex indices): t always, uv and the smooth normal where
    ``normals`` (the vertex normals) are given. ``origins`` (N, 3), or (1, 3): one origin for every ray. Returns
    where a triangle is parallel to its ray (t left 0 there)."""
    rays = np.ascontiguousarray(rays, dtype=np.int64)
    primitive = np.zeros(len(directions), dtype=np.int64)
    primitive[rays] = np.arange(len(rays))
    return moller_trumbore_faces(rays, corners, primitive, vertices, normals, directions, origins, out)


def moller_trumbore_faces(
    rays: npt.NDArray[Any],
    faces: npt.NDArray[Any],
    primitive: npt.NDArray[Any],
    vertices: npt.NDArray[Any],
    normals: npt.NDArray[Any] | None,
    directions: FloatArray,
    origins: FloatArray,
    out: tuple[npt.NDArray[Any], npt.NDArray[Any], npt.NDArray[Any]],
) -> BoolArray:
    """:func:`moller_trumbore` with each ray's triangle ``faces[primitive[ray]]`` (``primitive``: every ray's face,
    as a cast reports it), read in the loop rather than gathered first."""
    parallel = np.zeros(len(rays), dtype=np.bool_)
    if len(rays) == 0:
        return parallel
    surface = normals is not None
    _moller_trumbore(
        np.ascontiguousarray(rays, dtype=np.int64),
        np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(primitive, dtype=np.int64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(vertices if normals is None else normals, dtype=np.float64),
        directions,
        origins,
        surface,
        out[0],
        out[1],
        out[2],
        parallel,
    )
    return parallel


@exact_jit
def flying_jumps(z: FloatArray, hit: BoolArray, min_jump: float, relative_jump: float, tie: float) -> FloatArray:
    """(H, W): per pixel, the jump to the 4-neighbour (above, below, left, right; edges repeat) that differs
    most (a later one only where larger by more than ``tie``), 0 where it is within max(``min_jump``,
    ``relative_jump`` * z)."""
    height, width = z.shape
    out = np.zeros((height, width))
    for row in range(height):
        for column in range(width):
            here = z[row, column]
            best = 0.0
            for neighbour in range(4):
                r, c = row, column
                if neighbour == 0:
                    r = max(row - 1, 0)
                elif neighbour == 1:
                    r = min(row + 1, height - 1)
                elif neighbour == 2:
                    c = max(column - 1, 0)
                else:
                    c = min(column + 1, width - 1)
                jump = z[r, c] - here if hit[row, column] and hit[r, c] else 0.0
                if abs(jump) > abs(best) + tie:
                    best = jump
            threshold = relative_jump * here
            if not threshold >= min_jump:  # numpy's maximum: a NaN wins
                threshold = min_jump if threshold <= min_jump else threshold
            if abs(best) > threshold:
                out[row, column] = best
    return out


@exact_jit
def binomial_pass(padded: FloatArray, weights: FloatArray, divisor: float, axis: int) -> FloatArray:
    """One axis of the binomial filter: sum over k of ``weights[k]`` * the window shifted by k (0.0 + the first,
    then in k's order), divided by ``divisor``; ``padded`` holds len(weights) - 1 extra rows (axis 0) or
    columns (axis 1). A row of sums at a time, tap by tap: each pixel's sum in k's order, many pixels at once."""
    taps = weights.shape[0]
    height = padded.shape[0] - (taps - 1 if axis == 0 else 0)
    width = padded.shape[1] - (taps - 1 if axis == 1 else 0)
    out = np.empty((height, width))
    total = np.empty(width)
    for row in range(height):
        for column in range(width):
            total[column] = 0.0
        for k in range(taps):
            weight = weights[k]
            if axis == 0:
                for column in range(width):
                    total[column] += weight * padded[row + k, column]
            else:
                for column in range(width):
                    total[column] += weight * padded[row, column + k]
        for column in range(width):
            out[row, column] = total[column] / divisor
    return out


@exact_jit
def noisy_depth(
    z_true: FloatArray,
    jump: FloatArray,
    mix: FloatArray,
    flies: BoolArray,
    correlated: FloatArray,
    white: FloatArray,
    theta: FloatArray,
    facing: FloatArray,
    hit: BoolArray,
    shadowed: BoolArray,
    kept: FloatArray,
    parameters: FloatArray,
) -> tuple[npt.NDArray[np.uint16], BoolArray]:
    """The sensor's depth (uint16, 0: no return) and where it returned, from the truth and the draws (flat);
    ``parameters``: sqrt(correlated share), sqrt(1 - share), axial base, quadratic, offset, angle sigma,
    disparity constant, grazing cosine, dropout, maximum range."""
    correlated_gain, white_gain, base, quadratic, offset, angle = parameters[:6]
    disparity_constant, grazing_cos, dropout, max_range = parameters[6:10]
    half_pi = np.pi / 2.0
    count = z_true.shape[0]
    depth = np.zeros(count, dtype=np.uint16)
    valid = np.zeros(count, dtype=np.bool_)
    for i in range(count):
        z = z_true[i] + (mix[i] * jump[i] if flies[i] else 0.0)
        unit = correlated_gain * correlated[i] + white_gain * white[i]
        t = theta[i]
        room = half_pi - t
        if not room >= 1e-3:  # numpy's maximum: a NaN wins
            room = 1e-3 if room <= 1e-3 else room
        grazing = t * t / (room * room)
        near = z if (z >= 1.0 or z != z) else 1.0
        shifted = z - offset
        sigma = base + quadratic * (shifted * shifted) + angle / math.sqrt(near / 1000.0) * grazing
        z_noisy = z + sigma * unit
        disparity = np.rint(disparity_constant / (z_noisy if z_noisy > 0.0 else np.inf))
        z_quantised = disparity_constant / (disparity if disparity > 0.0 else np.inf)
        ok = hit[i] and not shadowed[i] and facing[i] > grazing_cos and kept[i] > dropout
        ok = ok and disparity > 0.0 and z_quantised < max_range
        valid[i] = ok
        if ok:
            depth[i] = np.uint16(np.rint(z_quantised))
    return depth, valid


@exact_jit
def vertex_normals(vertices: FloatArray, faces: npt.NDArray[np.int64]) -> FloatArray:
    """``kinect.vertex_normals``: each face's (v1 - v0) x (v2 - v0) added to its corners' sums, corner by corner
    in face order (numpy's bincount per corner and axis: 0.0 + corner 0's sum + corner 1's + corner 2's), then
    divided by the length sqrt((x * x + y * y) + z * z) (1 where 0)."""
    count = vertices.shape[0]
    sums = np.zeros((3, 3, count))
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x = vertices[b, 0] - vertices[a, 0]
        e1y = vertices[b, 1] - vertices[a, 1]
        e1z = vertices[b, 2] - vertices[a, 2]
        e2x = vertices[c, 0] - vertices[a, 0]
        e2y = vertices[c, 1] - vertices[a, 1]
        e2z = vertices[c, 2] - vertices[a, 2]
        fx = e1y * e2z - e1z * e2y
        fy = e1z * e2x - e1x * e2z
        fz = e1x * e2y - e1y * e2x
        for k in range(3):
            corner = faces[f, k]
            sums[k, 0, corner] += fx
            sums[k, 1, corner] += fy
            sums[k, 2, corner] += fz
    normals = np.empty((count, 3))
    for i in range(count):
        x = 0.0 + sums[0, 0, i] + sums[1, 0, i] + sums[2, 0, i]
        y = 0.0 + sums[0, 1, i] + sums[1, 1, i] + sums[2, 1, i]
        z = 0.0 + sums[0, 2, i] + sums[1, 2, i] + sums[2, 2, i]
        length = math.sqrt(x * x + y * y + z * z)
        if not length > 0.0:
            length = 1.0
        normals[i, 0] = x / length
        normals[i, 1] = y / length
        normals[i, 2] = z / length
    return normals


@exact_jit
def towards(points: FloatArray, source: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each point's distance from ``source`` and the unit direction to it (``kinect.projector_shadow``): offsets =
    points - source, lengths = sqrt((x * x + y * y) + z * z), offsets / length (1 where not positive)."""
    count = points.shape[0]
    lengths = np.empty(count)
    directions = np.empty((count, 3))
    for i in range(count):
        x = points[i, 0] - source[0]
        y = points[i, 1] - source[1]
        z = points[i, 2] - source[2]
        length = math.sqrt(x * x + y * y + z * z)
        lengths[i] = length
        divisor = length if length > 0.0 else 1.0
        directions[i, 0] = x / divisor
        directions[i, 1] = y / divisor
        directions[i, 2] = z / divisor
    return lengths, directions
