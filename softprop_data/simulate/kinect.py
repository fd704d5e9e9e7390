"""The v2 Kinect: flying pixels, the projector's IR shadow, correlated noise, disparity quantisation.

Also the CPU-independent part of v2 rendering: Embree (through open3d) only says *which* triangle a
ray hits; the distance, the barycentric coordinates and the normal are recomputed here in float64
with plain element-wise operations (Moller-Trumbore, compiled: ``kinect_kernels``), whose results are
IEEE-rounded the same way on every CPU. Embree's own ``t_hit``/``primitive_uvs`` differ by a few ulp
between CPUs (it picks SIMD kernels at run time), which flipped pixels of v1 renders from one machine to the next.

Nothing here draws in a data-dependent way: every random array has the image's size, so the
streams stay aligned whatever the scene holds. See docs/simulator.md ("The v2 Kinect").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from softprop_data.simulate.meshes import TriangleMesh

__all__ = ["KinectModel", "dot_rows", "exact_hits", "kinect_depth", "projector_shadow", "vertex_normals"]

FloatArray = npt.NDArray[np.floating[Any]]
_MISS = 4294967295  # RaycastingScene.INVALID_ID


@dataclass(frozen=True)
class KinectModel:
    """A structured-light Kinect (v1 hardware) for the v2 presets; lengths in mm.

    - axial noise sigma(z, theta) = axial_base + axial_quadratic * (z - axial_offset)^2
      + angle_sigma / sqrt(z / 1000) * theta^2 / (pi/2 - theta)^2 (Nguyen, Izadi & Lovell 2012),
      of which ``correlated_share`` of the variance is a spatially correlated field (a binomial,
      i.e. near-Gaussian, filter of ``correlation_order`` + 1 taps per axis: correlation
      length sqrt(order / 4) pixels) and the rest white;
    - depth quantised in disparity: z = K / round(K / z) with K = ``disparity_constant``
      (f * b in 1/8 pixel steps at 640x480, as in Handa et al. 2014's noise model);
    - the projector ``projector_offset_mm`` from the depth camera (camera frame, x right):
      points it cannot light return nothing;
    - flying pixels: a pixel whose 4-neighbour depth jumps by more than ``flying_jump`` * z
      (and ``flying_min_jump_mm``) returns, with probability ``flying_share``, a depth drawn
      uniformly between its own surface and the neighbour's.
    """

    projector_offset_mm: tuple[float, float, float] = (75.0, 0.0, 0.0)
    disparity_constant: float = 351_300.0
    axial_base_mm: float = 1.2
    axial_quadratic: float = 1.9e-6
    axial_offset_mm: float = 400.0
    angle_sigma_mm: float = 0.1
    correlated_share: float = 0.75
    correlation_order: int = 8
    flying_jump: float = 0.04
    flying_min_jump_mm: float = 20.0
    flying_share: float = 0.7
    shadow_tolerance_mm: float = 2.0
    grazing_cos: float = 0.17  # surfaces seen at more than ~80 degrees return nothing
    dropout: float = 0.003
    max_range_mm: float = 4000.0

    def to_dict(self) -> dict[str, Any]:
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}


def dot_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise dot products of (N, 3) arrays in a fixed order of plain operations (no BLAS, no SIMD sums)."""
    return np.asarray(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2])


def vertex_normals(mesh: TriangleMesh) -> FloatArray:
    """Unit vertex normals (area-weighted face normals, summed in a fixed order): plain operations, the
    same bits on every CPU. Orientation follows the faces' winding. One compiled loop
    (``kinect_kernels.vertex_normals``): the operations, in their order, of the numpy code before it (each
    face's cross product added to its corners' sums in face order, corner by corner, as ``np.bincount`` adds)."""
    from softprop_data.simulate.kinect_kernels import vertex_normals as compiled  # numba: imported on first use

    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    return compiled(vertices, np.ascontiguousarray(mesh.faces, dtype=np.int64))


def exact_hits(
    meshes: list[TriangleMesh],
    hits: dict[str, npt.NDArray[Any]],
    origins: FloatArray,
    directions: FloatArray,
    surface: bool = True,
    normals: Callable[[int], FloatArray] | None = None,
) -> dict[str, npt.NDArray[Any]]:
    """``hits`` (a cast's result) with ``t_hit``, ``primitive_uvs`` and ``primitive_normals`` recomputed.

    Only ``geometry_ids`` and ``primitive_ids`` are read: the hit triangle of each ray, in float64
    (Moller-Trumbore against ``origins`` + t ``directions``, float64). Normals are the smooth
    (barycentric) interpolation of :func:`vertex_normals`, not face normals: continuous across
    edges, so a ray through a shared edge shades the same whichever triangle Embree picks (pixel
    centres of a camera on a symmetry axis of a surface of revolution hit edges often). The sign
    does not matter: renders use |cosine|. ``surface=False`` skips uvs and normals (left 0). A ray
    whose triangle turns out parallel to it (never, in practice) is reported as a miss. ``normals(i)``
    gives mesh i's vertex normals where the caller keeps them (default: computed here).

    The arithmetic is one compiled loop over the rays (:mod:`softprop_data.simulate.kinect_kernels`): the same
    element-wise float64 operations, in the same order, as the numpy code before it, so the same bits.
    """
    from softprop_data.simulate.kinect_kernels import moller_trumbore_faces  # numba: imported on first use

    geometry = hits["geometry_ids"]
    primitive = hits["primitive_ids"].astype(np.int64)
    count = len(geometry)
    out = _HitArrays(np.zeros(count), np.zeros((count, 2)), np.zeros((count, 3)))
    geometry_out = geometry.copy()
    origins = np.asarray(origins, dtype=np.float64)
    one_origin = origins.ndim == 2 and len(origins) > 0 and origins.strides[0] == 0  # camera rays: broadcast
    rays_o = np.ascontiguousarray(origins[:1] if one_origin else origins, dtype=np.float64)
    rays_d = np.ascontiguousarray(directions, dtype=np.float64)
    for index, mesh in enumerate(meshes):
        rays = np.flatnonzero(geometry == index)
        if len(rays) == 0:
            continue
        smooth = None
        if surface:
            smooth = vertex_normals(mesh) if normals is None else normals(index)
        parallel = moller_trumbore_faces(rays, mesh.faces, primitive, mesh.vertices, smooth, rays_d, rays_o, out)
        geometry_out[rays[parallel]] = _MISS
    return {
        "t_hit": out.t,
        "geometry_ids": geometry_out,
        "primitive_ids": hits["primitive_ids"],
        "primitive_uvs": out.uv,
        "primitive_normals": out.normal,
    }


class _HitArrays(NamedTuple):
    t: FloatArray
    uv: FloatArray
    normal: FloatArray


def projector_shadow(
    cast: Callable[[FloatArray, FloatArray], dict[str, npt.NDArray[Any]]],
    meshes: list[TriangleMesh],
    points: FloatArray,
    triangles: tuple[npt.NDArray[Any], npt.NDArray[Any]],
    projector: FloatArray,
    tolerance_mm: float,
) -> npt.NDArray[np.bool_]:
    """Which ``points`` (hit points, (N, 3), the scene's frame) the projector at ``projector`` cannot light.

    A ray from the projector towards each point; the point is in shadow when the ray first hits
    something (distance recomputed exactly) more than ``tolerance_mm`` (+ 0.2%) before it. A ray
    whose first hit is the point's own triangle (``triangles``: geometry and primitive ids) is lit.
    """
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    from softprop_data.simulate.kinect_kernels import towards  # numba: imported on first use

    projector = np.ascontiguousarray(projector, dtype=np.float64).reshape(3)
    lengths, directions = towards(np.ascontiguousarray(points, dtype=np.float64), projector)
    origins = np.broadcast_to(projector, points.shape)
    hits = cast(origins, directions)
    other = np.flatnonzero((hits["geometry_ids"] != triangles[0]) | (hits["primitive_ids"] != triangles[1]))
    other = other[hits["geometry_ids"][other] != _MISS]
    subset = {key: hits[key][other] for key in ("geometry_ids", "primitive_ids")}
    t = exact_hits(meshes, subset, origins[other], directions[other], surface=False)["t_hit"]
    shadowed = np.zeros(len(points), dtype=bool)
    shadowed[other] = t < lengths[other] - (tolerance_mm + 0.002 * lengths[other])
    return shadowed


def _binomial_filter(field: FloatArray, order: int) -> FloatArray:
    """A separable binomial filter (a near-Gaussian of variance order / 4 px^2), normalised so that
    white unit noise stays unit variance. Exact integer weights and a fixed order of sums: the
    same bits on every CPU."""
    if order <= 0:
        return field
    weights = [float(math.comb(order, k)) for k in range(order + 1)]
    gain = math.sqrt(sum(w * w for w in weights)) / 2.0**order  # per axis
    half = order // 2
    divisor = 2.0**order * gain
    out = field
    from softprop_data.simulate.kinect_kernels import binomial_pass  # numba: imported on first use

    for axis in (0, 1):
        padded = np.pad(out, [(half, order - half) if a == axis else (0, 0) for a in (0, 1)], mode="reflect")
        out = binomial_pass(np.ascontiguousarray(padded, dtype=np.float64), np.array(weights), divisor, axis)
    return out


def _flying(z: FloatArray, hit: npt.NDArray[np.bool_], model: KinectModel) -> FloatArray:
    """Per pixel (H, W), the depth jump to the 4-neighbour that differs most (0: no depth edge there)."""
    from softprop_data.simulate.kinect_kernels import flying_jumps  # numba: imported on first use

    z = np.ascontiguousarray(z, dtype=np.float64)
    hit = np.ascontiguousarray(hit, dtype=np.bool_)
    return flying_jumps(z, hit, float(model.flying_min_jump_mm), float(model.flying_jump), 1e-6)  # ties: the first


def kinect_depth(
    z_true: FloatArray,
    facing: FloatArray,
    hit: npt.NDArray[np.bool_],
    shadowed: npt.NDArray[np.bool_],
    resolution: tuple[int, int],
    rng: np.random.Generator,
    model: KinectModel,
) -> tuple[npt.NDArray[np.uint16], npt.NDArray[np.bool_]]:
    """The sensor's depth (mm, uint16, 0 = no return) and where it returned, per pixel (flat, row-major).

    ``z_true`` is the exact z of each pixel's first hit, ``facing`` the |cosine| between its ray
    and the surface normal, ``shadowed`` where the projector cannot light it. Draws, always of the
    image's size: the flying-pixel mix and choice, the correlated and the white noise, dropouts.
    """
    from softprop_data.simulate.kinect_kernels import noisy_depth  # numba: imported on first use

    width, height = resolution
    count = width * height
    jump = _flying(z_true.reshape(height, width), hit.reshape(height, width), model).reshape(-1)
    mix = rng.random(count)
    flies = rng.random(count) < model.flying_share
    correlated = _binomial_filter(rng.standard_normal((height, width)), model.correlation_order).reshape(-1)
    white = rng.standard_normal(count)
    share = min(max(model.correlated_share, 0.0), 1.0)
    theta = np.arccos(np.clip(facing, 0.0, 1.0))
    kept = rng.random(count)  # dropouts where not above model.dropout
    parameters = [math.sqrt(share), math.sqrt(1.0 - share), model.axial_base_mm, model.axial_quadratic]
    parameters += [model.axial_offset_mm, model.angle_sigma_mm, model.disparity_constant, model.grazing_cos]
    parameters += [model.dropout, model.max_range_mm]
    real = [np.ascontiguousarray(a, dtype=np.float64) for a in (z_true, jump, mix, correlated, white, theta, facing)]
    masks = [np.ascontiguousarray(a, dtype=np.bool_) for a in (flies, hit, shadowed)]
    # z = z_true + flying jump; sigma(z, theta); z + sigma * unit noise; disparity quantisation; the returns
    z_f, jump_f, mix_f, correlated_f, white_f, theta_f, facing_f = real
    depth, valid = noisy_depth(
        z_f,
        jump_f,
        mix_f,
        masks[0],
        correlated_f,
        white_f,
        theta_f,
        facing_f,
        masks[1],
        masks[2],
        kept,
        np.array(parameters),
    )
    return depth, valid
