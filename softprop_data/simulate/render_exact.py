"""The v2 (exact) renderer's compiled steps, the same bits as the numpy code before them
(:mod:`softprop_data.simulate.render` calls them): a view's cast without the rays that can only meet the curtain,
the internal cameras' shading and exposure, a view's shading."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from softprop_data.simulate.bodies import TagSpec
from softprop_data.simulate.meshes import TriangleMesh
from softprop_data.simulate.tags import tag_colors

__all__ = ["CastScene", "cast_view", "exposed_inside", "shade_view"]

FloatArray = npt.NDArray[np.floating[Any]]


class CastScene(Protocol):
    """What these steps need of a frame's scene (``render.FrameScene`` is one): its meshes in geometry order, the
    tags and where they sit, and Embree's cast. Only this, so that ``render`` imports this module, never back."""

    @property
    def meshes(self) -> Sequence[TriangleMesh]: ...
    @property
    def body(self) -> TriangleMesh: ...
    @property
    def tags(self) -> TagSpec | None: ...
    @property
    def tag_ids(self) -> list[int]: ...
    @property
    def tag_poses(self) -> list[FloatArray]: ...
    @property
    def tag_geometry(self) -> int: ...
    @property
    def occluder_geometry(self) -> int: ...
    def cast(self, origins: FloatArray, directions: FloatArray) -> dict[str, npt.NDArray[Any]]:
        """The hits of the rays (``geometry_ids``, ``primitive_ids`` and the rest of Open3D's answer)."""
        ...


VIEW_MARGIN_PX = 1.0  # Embree's float32 rays and triangles stray far less than a pixel
PLANE_TOLERANCE = 1e-4  # and far less than this in barycentric coordinates on the curtain (1e-7 or so)
MAX_PLANE_FACES = 16
MOST_RAYS = 0.75  # where more of a view's rays than this may meet something else than the curtain, cast them all


def cast_view(
    scene: CastScene,
    origins: FloatArray,
    directions: FloatArray,
    intrinsics: FloatArray,
    resolution: tuple[int, int],
    pose: FloatArray,
) -> dict[str, npt.NDArray[Any]]:
    """The triangle each ray of a camera meets (``geometry_ids``, ``primitive_ids``: what ``scene.cast`` returns),
    the rays being ``render.camera_rays`` of ``intrinsics``, ``resolution`` and ``pose`` (T_scene_camera).

    Embree casts only the rays that may meet something other than the curtain (mesh 1): pixels within
    ``VIEW_MARGIN_PX`` of a triangle's projected bounding rectangle, for every other mesh
    (:func:`~softprop_data.simulate.render_kernels.mark_projected`). No other ray can meet anything but the
    curtain's few faces, which a float64 test decides (``plane_hits``) wherever Embree's float32 cannot decide
    otherwise (more than ``PLANE_TOLERANCE`` inside a face or outside all); the rest are cast too. Where a
    triangle is not in front of the camera, the curtain has many faces or most rays are near something, every
    ray is cast."""
    from softprop_data.simulate.render_kernels import covered, mark_projected, plane_hits  # numba: on first use

    width, height = resolution
    background = scene.meshes[1]
    if len(background.faces) > MAX_PLANE_FACES:
        return scene.cast(origins, directions)
    camera = np.array([intrinsics[0, 0], intrinsics[0, 2], intrinsics[1, 1], intrinsics[1, 2]], dtype=np.float64)
    pose = np.ascontiguousarray(pose, dtype=np.float64)
    cover = np.zeros((height + 1, width + 1), dtype=np.int32)
    for index, mesh in enumerate(scene.meshes):
        if index == 1:
            continue
        vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        if not mark_projected(vertices, faces, pose, camera, VIEW_MARGIN_PX, cover):
            return scene.cast(origins, directions)
    needed = covered(cover)
    if np.count_nonzero(needed) > MOST_RAYS * len(needed):
        return scene.cast(origins, directions)
    free = np.flatnonzero(~needed)
    geometry = np.empty(len(needed), dtype=np.uint32)
    primitive = np.empty(len(needed), dtype=np.uint32)
    ambiguous = plane_hits(
        free,
        np.ascontiguousarray(background.vertices, dtype=np.float64),
        np.ascontiguousarray(background.faces, dtype=np.int64),
        np.ascontiguousarray(directions, dtype=np.float64),
        np.ascontiguousarray(pose[:3, 3]),
        1,
        PLANE_TOLERANCE,
        geometry,
        primitive,
    )
    needed[free[ambiguous]] = True
    cast = np.flatnonzero(needed)
    hits = scene.cast(origins[cast], directions[cast])
    geometry[cast] = hits["geometry_ids"]
    primitive[cast] = hits["primitive_ids"]
    return {"geometry_ids": geometry, "primitive_ids": primitive}


def exposed_inside(
    scene: CastScene,
    colors: npt.NDArray[np.uint8],
    cameras: list[tuple[FloatArray, tuple[int, int], FloatArray]],
    rng: np.random.Generator,
    light_range_mm: float,
    hits: dict[str, npt.NDArray[Any]],
    directions: FloatArray,
    ray_z: FloatArray,
) -> list[npt.NDArray[np.uint8]]:
    """``render.render_internal``'s shading and exposure of exact hits, compiled (``render_kernels.shade_inside``
    and ``expose``): numpy's expressions in its order, the same draws in the same order, so the same bits."""
    from softprop_data.simulate.render_kernels import expose, shade_inside  # numba: on first use

    image = np.zeros((len(directions), 3))
    shade_inside(
        np.ascontiguousarray(hits["geometry_ids"], dtype=np.uint32),
        np.ascontiguousarray(hits["primitive_ids"], dtype=np.uint32),
        np.ascontiguousarray(hits["primitive_uvs"], dtype=np.float64),
        np.ascontiguousarray(hits["primitive_normals"], dtype=np.float64),
        np.ascontiguousarray(hits["t_hit"], dtype=np.float64),
        np.ascontiguousarray(directions, dtype=np.float64),
        np.ascontiguousarray(ray_z, dtype=np.float64),
        np.ascontiguousarray(scene.body.faces, dtype=np.int64),
        colors.astype(np.float64),
        float(light_range_mm),
        image,
    )
    images = []
    start = 0
    for _, (width, height), _ in cameras:
        gain = float(rng.normal(1.0, 0.02))  # exposure jitter per camera, drawn before its noise
        noise = rng.normal(0.0, 1.0, (width * height, 3))
        out = np.empty((width * height, 3), dtype=np.uint8)
        expose(image[start : start + width * height], gain, noise, out)
        images.append(out.reshape(height, width, 3))
        start += width * height
    return images


def shade_view(
    scene: CastScene,
    palette: FloatArray,
    geometry: npt.NDArray[np.int64],
    facing: npt.NDArray[Any],
    origins: FloatArray,
    directions: FloatArray,
    distance: npt.NDArray[np.float64],
    primitives: npt.NDArray[Any],
    pixel_angle: float,
) -> npt.NDArray[np.float32]:
    """``render._shade`` of a v2 view, compiled (``render_kernels.shade_outside``): the tag plates' texture as
    numpy computes it, then each pixel's colour (``palette`` rows: anything else, the body, the curtain, an
    occluder) and light in numpy's float32 operations, so the same bits."""
    from softprop_data.simulate.render_kernels import shade_outside  # numba: on first use

    tag_color: FloatArray = np.zeros((1, 3))
    if scene.tags is not None:
        on_tag = np.flatnonzero(geometry == scene.tag_geometry)
        if len(on_tag):
            points = origins[on_tag] + directions[on_tag] * distance[on_tag, None]
            footprint = distance[on_tag] * pixel_angle / np.maximum(facing[on_tag], 0.2)
            quads = primitives[on_tag] // 2
            tag_color = tag_colors(points, quads, footprint, scene.tags, scene.tag_ids, scene.tag_poses)
    color = np.empty((len(geometry), 3), dtype=np.float32)
    shade_outside(
        np.ascontiguousarray(geometry, dtype=np.int64),
        np.ascontiguousarray(facing, dtype=np.float64),
        np.ascontiguousarray(palette, dtype=np.float64),
        scene.occluder_geometry,
        scene.tag_geometry if scene.tags is not None else -1,
        np.ascontiguousarray(tag_color, dtype=np.float64),
        color,
    )
    return color
