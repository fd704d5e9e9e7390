"""Compiled loops of the v2 renderer (:mod:`softprop_data.simulate.render_exact`): the tests that let a view's cast
leave out the rays that can only meet the curtain (:func:`mark_projected`, :func:`covered`, :func:`plane_hits`),
the internal cameras' shading and exposure, a view's shading, hit points and colour noise.

Each that computes a pixel is the very expressions of the element-wise numpy code it replaced, operation for
operation and in the same order (float64, or float32 where numpy computed in float32), each IEEE-rounded: the same
bits on every CPU. The casting tests are decisions with wide margins, not measurements. Compiled without
``fastmath`` (``softprop_data._numba.exact_jit``); imported on first use, compiled once per machine and CPU, then
cached.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from softprop_data._numba import exact_jit

__all__ = [
    "covered",
    "expose",
    "expose_view",
    "hit_points",
    "mark_projected",
    "plane_hits",
    "shade_inside",
    "shade_outside",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_MISS = 4294967295  # RaycastingScene.INVALID_ID


@exact_jit
def mark_projected(
    vertices: FloatArray,
    faces: npt.NDArray[np.int64],
    pose: FloatArray,
    camera: FloatArray,
    margin: float,
    cover: npt.NDArray[np.int32],
) -> bool:
    """Count, in ``cover`` ((H + 1, W + 1), as corner differences: its 2-D cumulative sum, cut to (H, W), counts
    per pixel), the triangles within ``margin`` pixels of whose projected bounding rectangle a pixel's centre lies
    (camera ``pose``, T_scene_camera, z forward; ``camera``: fx, cx, fy, cy): no other pixel's ray can meet a
    triangle. False (some counted) where a corner of a triangle is not in front of the camera (or not finite):
    then the projection does not bound the triangle. A decision, not a measurement: its arithmetic does not reach
    any output."""
    height, width = cover.shape[0] - 1, cover.shape[1] - 1
    fx, cx, fy, cy = camera[0], camera[1], camera[2], camera[3]
    count = vertices.shape[0]
    columns = np.empty(count)
    rows = np.empty(count)
    front = np.empty(count, dtype=np.bool_)
    for i in range(count):
        px = vertices[i, 0] - pose[0, 3]
        py = vertices[i, 1] - pose[1, 3]
        pz = vertices[i, 2] - pose[2, 3]
        qx = pose[0, 0] * px + pose[1, 0] * py + pose[2, 0] * pz
        qy = pose[0, 1] * px + pose[1, 1] * py + pose[2, 1] * pz
        qz = pose[0, 2] * px + pose[1, 2] * py + pose[2, 2] * pz
        front[i] = qz > 1e-6 and abs(qx) < 1e300 and abs(qy) < 1e300 and qz < 1e300
        columns[i] = fx * qx / qz + cx if front[i] else 0.0
        rows[i] = fy * qy / qz + cy if front[i] else 0.0
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if not (front[a] and front[b] and front[c]):
            return False
        low_column = min(max(min(columns[a], columns[b], columns[c]) - margin, -1.0), float(width))
        high_column = min(max(max(columns[a], columns[b], columns[c]) + margin, -1.0), float(width))
        low_row = min(max(min(rows[a], rows[b], rows[c]) - margin, -1.0), float(height))
        high_row = min(max(max(rows[a], rows[b], rows[c]) + margin, -1.0), float(height))
        c0, c1 = max(math.ceil(low_column), 0), min(math.floor(high_column), width - 1)
        r0, r1 = max(math.ceil(low_row), 0), min(math.floor(high_row), height - 1)
        if c0 > c1 or r0 > r1:
            continue
        cover[r0, c0] += 1
        cover[r0, c1 + 1] -= 1
        cover[r1 + 1, c0] -= 1
        cover[r1 + 1, c1 + 1] += 1
    return True


@exact_jit
def plane_hits(
    rays: npt.NDArray[np.int64],
    vertices: FloatArray,
    faces: npt.NDArray[np.int64],
    directions: FloatArray,
    origin: FloatArray,
    geometry: int,
    tolerance: float,
    geometry_out: npt.NDArray[np.uint32],
    primitive_out: npt.NDArray[np.uint32],
) -> BoolArray:
    """Which of a few triangles (``faces`` of the curtain, mesh ``geometry``) each of ``rays`` (indices into
    ``directions``, unit; one ``origin``) meets, where no other mesh is in its way: (``geometry``, the face) into
    ``geometry_out`` and ``primitive_out`` at the ray's index where it meets one face well inside (barycentric
    coordinates more than ``tolerance`` from every edge, in front of the origin) and passes every other well outside,
    the miss id where it passes all well outside. Returns where neither holds (near an edge, grazing, two faces):
    those rays are cast. Float64 here against Embree's float32 rounding, far below ``tolerance``: what Embree
    returns for the rays decided here. A decision, not a measurement: its arithmetic does not reach any output."""
    count = faces.shape[0]
    e1 = np.empty((count, 3))
    e2 = np.empty((count, 3))
    s = np.empty((count, 3))
    q = np.empty((count, 3))
    e2q = np.empty(count)
    scale = np.empty(count)
    reach = np.empty(count)
    for f in range(count):
        for k in range(3):
            e1[f, k] = vertices[faces[f, 1], k] - vertices[faces[f, 0], k]
            e2[f, k] = vertices[faces[f, 2], k] - vertices[faces[f, 0], k]
            s[f, k] = origin[k] - vertices[faces[f, 0], k]
        q[f, 0] = s[f, 1] * e1[f, 2] - s[f, 2] * e1[f, 1]
        q[f, 1] = s[f, 2] * e1[f, 0] - s[f, 0] * e1[f, 2]
        q[f, 2] = s[f, 0] * e1[f, 1] - s[f, 1] * e1[f, 0]
        e2q[f] = e2[f, 0] * q[f, 0] + e2[f, 1] * q[f, 1] + e2[f, 2] * q[f, 2]
        length1 = math.sqrt(e1[f, 0] ** 2 + e1[f, 1] ** 2 + e1[f, 2] ** 2)
        scale[f] = 1e-6 * length1 * math.sqrt(e2[f, 0] ** 2 + e2[f, 1] ** 2 + e2[f, 2] ** 2)
        reach[f] = tolerance * (abs(s[f, 0]) + abs(s[f, 1]) + abs(s[f, 2]) + 1.0)
    ambiguous = np.zeros(rays.shape[0], dtype=np.bool_)
    for r in range(rays.shape[0]):
        ray = rays[r]
        dx, dy, dz = directions[ray, 0], directions[ray, 1], directions[ray, 2]
        found = -1
        unsure = False
        for f in range(count):
            px = dy * e2[f, 2] - dz * e2[f, 1]
            py = dz * e2[f, 0] - dx * e2[f, 2]
            pz = dx * e2[f, 1] - dy * e2[f, 0]
            det = e1[f, 0] * px + e1[f, 1] * py + e1[f, 2] * pz
            if not abs(det) > scale[f]:  # grazing, degenerate or not finite
                unsure = True
                break
            inverse = 1.0 / det
            u = (s[f, 0] * px + s[f, 1] * py + s[f, 2] * pz) * inverse
            v = (dx * q[f, 0] + dy * q[f, 1] + dz * q[f, 2]) * inverse
            t = e2q[f] * inverse
            if u < -tolerance or v < -tolerance or u + v > 1.0 + tolerance or t < -reach[f]:
                continue  # well outside
            if u > tolerance and v > tolerance and u + v < 1.0 - tolerance and t > reach[f] and found < 0:
                found = f
                continue
            unsure = True  # near an edge or the origin, or a second face
            break
        if unsure:
            ambiguous[r] = True
        elif found >= 0:
            geometry_out[ray] = geometry
            primitive_out[ray] = found
        else:
            geometry_out[ray] = _MISS
            primitive_out[ray] = _MISS
    return ambiguous


@exact_jit
def covered(cover: npt.NDArray[np.int32]) -> BoolArray:
    """Where the 2-D cumulative sum of ``cover`` ((H + 1, W + 1) corner differences), cut to (H, W), is not 0:
    flat, row-major."""
    height, width = cover.shape[0] - 1, cover.shape[1] - 1
    out = np.empty(height * width, dtype=np.bool_)
    column_sums = np.zeros(width, dtype=np.int64)
    for row in range(height):
        running = 0
        for column in range(width):
            column_sums[column] += cover[row, column]
            running += column_sums[column]
            out[row * width + column] = running != 0
    return out


@exact_jit
def hit_points(origin: FloatArray, directions: FloatArray, t: FloatArray, rays: npt.NDArray[np.int64]) -> FloatArray:
    """``origin + directions[rays] * t[rays, None]``, row by row: numpy's expression."""
    points = np.empty((rays.shape[0], 3))
    for r in range(rays.shape[0]):
        ray = rays[r]
        for k in range(3):
            points[r, k] = origin[k] + directions[ray, k] * t[ray]
    return points


@exact_jit
def shade_inside(
    geometry: npt.NDArray[np.uint32],
    primitive: npt.NDArray[np.uint32],
    uv: FloatArray,
    normal: FloatArray,
    t: FloatArray,
    directions: FloatArray,
    ray_z: FloatArray,
    faces: npt.NDArray[np.int64],
    colors: FloatArray,
    light_range: float,
    image: FloatArray,
) -> None:
    """The internal cameras' head-lit albedo (``render_internal``, exact hits), into ``image`` (N, 3) where a ray
    meets the body (geometry 0; elsewhere left as it is): the painted colours interpolated, albedo = (c0 * (1.0 - u
    - v) + c1 * u) + c2 * v, facing = |dot(normal, direction)|, light = (0.35 + 0.65 * facing) / (1.0 + (t /
    range) ** 2) * ray_z, image = albedo * light * 1.6: numpy's expressions, in its order."""
    for i in range(geometry.shape[0]):
        if geometry[i] != 0:
            continue
        face = primitive[i]
        a, b, c = faces[face, 0], faces[face, 1], faces[face, 2]
        u = uv[i, 0]
        v = uv[i, 1]
        w = 1.0 - u - v
        facing = abs(
            normal[i, 0] * directions[i, 0] + normal[i, 1] * directions[i, 1] + normal[i, 2] * directions[i, 2]
        )
        q = t[i] / light_range
        light = (0.35 + 0.65 * facing) / (1.0 + q * q) * ray_z[i]
        for k in range(3):
            albedo = colors[a, k] * w + colors[b, k] * u + colors[c, k] * v
            image[i, k] = albedo * light * 1.6


@exact_jit
def expose(block: FloatArray, gain: float, noise: FloatArray, out: npt.NDArray[np.uint8]) -> None:
    """A camera's pixels (``render_internal``): exposure ``gain``, then shot-scaled sensor ``noise``, clipped to
    0..255 and truncated to uint8: b = block * gain; b + noise * (1.0 + sqrt(max(b, 0.0) / 32.0)), numpy's
    expressions in its order."""
    rows, channels = block.shape
    for i in range(rows):
        for k in range(channels):
            b = block[i, k] * gain
            shot = math.sqrt((0.0 if b < 0.0 else b) / 32.0)  # numpy's maximum: a NaN stays
            b = b + noise[i, k] * (1.0 + shot)
            b = 0.0 if b < 0.0 else (255.0 if b > 255.0 else b)
            out[i, k] = np.uint8(b)


@exact_jit
def shade_outside(
    geometry: npt.NDArray[np.int64],
    facing: FloatArray,
    palette: FloatArray,
    occluder_geometry: int,
    tag_geometry: int,
    tag_color: FloatArray,
    color: npt.NDArray[np.float32],
) -> None:
    """``render._shade`` of a view, into ``color`` (N, 3) float32: the colour of what each ray meets (``palette``
    rows: anything else, the body, the curtain, an occluder (geometry 0, 1 and ``occluder_geometry``); a tag
    plate's row of ``tag_color``, in ray order, where ``geometry`` is ``tag_geometry``), each rounded to float32
    as numpy assigns it, times the head-light in float32: 1 on the curtain, else 0.45 + 0.55 * float32(facing)."""
    tag = 0
    for i in range(geometry.shape[0]):
        g = geometry[i]
        row = 0
        if g == 0:
            row = 1
        elif g == 1:
            row = 2
        elif g == occluder_geometry and occluder_geometry >= 0:
            row = 3
        on_tag = g == tag_geometry and tag_geometry >= 0
        light = np.float32(1.0)
        if g != 1:
            light = np.float32(0.45) + np.float32(0.55) * np.float32(facing[i])
        for k in range(3):
            value = np.float32(tag_color[tag, k]) if on_tag else np.float32(palette[row, k])
            color[i, k] = value * light
        if on_tag:
            tag += 1


@exact_jit
def expose_view(color: npt.NDArray[np.float32], noise: npt.NDArray[np.float32]) -> npt.NDArray[np.uint8]:
    """A view's colour image (``render._capture``): float32 colour + float32 noise * 2, clipped to 0..255 in float32,
    truncated to uint8; ``noise`` (N, 1), one draw per pixel for its three channels."""
    rows, channels = color.shape
    out = np.empty((rows, channels), dtype=np.uint8)
    two = np.float32(2.0)
    low = np.float32(0.0)
    high = np.float32(255.0)
    for i in range(rows):
        shift = noise[i, 0] * two
        for k in range(channels):
            value = color[i, k] + shift
            value = low if value < low else (high if value > high else value)
            out[i, k] = np.uint8(value)
    return out
