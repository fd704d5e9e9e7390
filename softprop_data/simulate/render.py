"""Ray-cast rendering of internal camera images and Kinect-like depth and colour (open3d, CPU).

Internal images: barycentric interpolation of the painted vertex colours, a head-light with
distance fall-off and vignetting, per-frame exposure jitter, and sensor noise.
External views: z-depth with depth-dependent noise, Kinect-like quantisation, dropouts at
grazing angles; a colour image registered to the depth (green curtain, gloved hands, tags).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._open3d import open3d
from softprop_data.records.dataset import PixelClass
from softprop_data.simulate.bodies import TagSpec
from softprop_data.simulate.geometry import transform_points
from softprop_data.simulate.kinect import (
    KinectModel,
    dot_rows,
    exact_hits,
    kinect_depth,
    projector_shadow,
    vertex_normals,
)
from softprop_data.simulate.meshes import TriangleMesh
from softprop_data.simulate.tags import tag_colors, tag_meshes

__all__ = [
    "ExternalRender",
    "FrameScene",
    "KinectModel",
    "KinectNoise",
    "camera_rays",
    "render_external",
    "render_internal",
    "set_raycast_threads",
    "tag_meshes",
]

FloatArray = npt.NDArray[np.floating[Any]]

CURTAIN_GREEN = np.array([40.0, 165.0, 70.0])
GLOVE_BLUE = np.array([60.0, 55.0, 190.0])
_MISS = 4294967295  # RaycastingScene.INVALID_ID


@dataclass(frozen=True)
class KinectNoise:
    """Depth noise: sigma(z) = base + quadratic * z^2 (mm), quantisation step = step_quadratic * z^2."""

    base_sigma_mm: float = 0.6
    quadratic_sigma: float = 1.4e-6
    step_quadratic: float = 2.85e-6
    grazing_cos: float = 0.17  # surfaces seen at more than ~80 degrees return nothing
    dropout: float = 0.003
    max_range_mm: float = 4000.0


@dataclass(frozen=True)
class ExternalRender:
    depth: npt.NDArray[np.uint16]  # (H, W) mm, 0 = no return
    color: npt.NDArray[np.uint8]  # (H, W, 3) RGB registered to depth
    visibility: npt.NDArray[np.bool_]  # (H, W) pixels whose valid depth is the body
    points_body: npt.NDArray[np.float32]  # (N, 3) mm, body frame, from the noisy depth of visible pixels
    point_colors: npt.NDArray[np.uint8]  # (N, 3)
    pixel_class: npt.NDArray[np.uint8] | None  # (H, W) PixelClass of every depth pixel (when asked for)


@functools.cache
def _pixel_grid(width: int, height: int) -> tuple[FloatArray, FloatArray]:
    """Pixel centres at integer coordinates, the OpenCV and ROS CameraInfo convention."""
    columns, rows = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return columns.reshape(-1), rows.reshape(-1)


@functools.lru_cache(maxsize=64)
def _camera_directions(intrinsics: tuple[float, ...], width: int, height: int) -> tuple[FloatArray, FloatArray]:
    fx, cx, fy, cy = intrinsics
    columns, rows = _pixel_grid(width, height)
    directions = np.column_stack([(columns - cx) / fx, (rows - cy) / fy, np.ones_like(columns)])
    norms = np.linalg.norm(directions, axis=1)
    return directions / norms[:, None], 1.0 / norms


def camera_rays(
    intrinsics: FloatArray, width: int, height: int, pose: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Ray origins, unit directions (in the pose's parent frame), and each ray's z in camera units."""
    key = (float(intrinsics[0, 0]), float(intrinsics[0, 2]), float(intrinsics[1, 1]), float(intrinsics[1, 2]))
    unit, ray_z = _camera_directions(key, width, height)
    return np.broadcast_to(pose[:3, 3], unit.shape), unit @ pose[:3, :3].T, ray_z


_RAYCAST_THREADS = [0]  # 0: Embree's own choice (every core)


def set_raycast_threads(count: int) -> None:
    """Threads for building and casting (0: every core). A worker process of its own among others takes 1: the
    cores are shared out between processes already. The rays hit the same triangles whatever the count."""
    _RAYCAST_THREADS[0] = count


def _scene(meshes: list[TriangleMesh]) -> Any:
    o3d = open3d()
    scene = o3d.t.geometry.RaycastingScene(nthreads=_RAYCAST_THREADS[0])
    for mesh in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(mesh.faces, dtype=np.uint32)),
        )
    return scene


def _cast(scene: Any, origins: FloatArray, directions: FloatArray) -> dict[str, npt.NDArray[Any]]:
    o3d = open3d()
    rays = np.empty((len(origins), 6), dtype=np.float32)
    rays[:, :3], rays[:, 3:] = origins, directions
    rays = o3d.core.Tensor(rays)
    result = scene.cast_rays(rays, nthreads=_RAYCAST_THREADS[0])
    return {
        key: result[key].numpy()
        for key in ("t_hit", "geometry_ids", "primitive_ids", "primitive_uvs", "primitive_normals")
    }


def _interpolate(
    values: FloatArray, faces: npt.NDArray[np.int32], primitives: npt.NDArray[Any], uvs: npt.NDArray[Any]
) -> FloatArray:
    corners = faces[primitives]
    u, v = uvs[:, 0:1].astype(np.float64), uvs[:, 1:2].astype(np.float64)
    return np.asarray(values[corners[:, 0]] * (1.0 - u - v) + values[corners[:, 1]] * u + values[corners[:, 2]] * v)


class FrameScene:
    """Everything a frame's rays can hit, in the body frame: one BVH serves every camera.

    Geometry order: the body, the background (given in the world, moved into the body frame),
    the tags (if any), the occluders (if any). External rays are moved into the body frame too.
    """

    def __init__(
        self,
        body: TriangleMesh,
        occluders: TriangleMesh | None,
        background_world: TriangleMesh,
        tags: TagSpec | None,
        world_body: FloatArray,
    ) -> None:
        self.body = body
        self.world_body = world_body
        self.tags = tags
        body_world = np.linalg.inv(world_body)
        background = TriangleMesh(transform_points(body_world, background_world.vertices), background_world.faces)
        self.meshes = [body, background]
        self.tag_geometry = -1
        if tags is not None:
            self.tag_mesh, self.tag_ids, self.tag_poses = tag_meshes(tags)
            self.tag_geometry = len(self.meshes)
            self.meshes.append(self.tag_mesh)
        self.occluder_geometry = -1
        if occluders is not None:
            self.occluder_geometry = len(self.meshes)
            self.meshes.append(occluders)
        self._scene = _scene(self.meshes)
        self._without_occluders: Any = None
        self._body_only: Any = None
        self._normals: dict[int, FloatArray] = {}

    def normals(self, index: int) -> FloatArray:
        """Mesh ``index``'s vertex normals (:func:`~softprop_data.simulate.kinect.vertex_normals`), computed once
        per frame: the internal cameras and every view read the same."""
        if index not in self._normals:
            self._normals[index] = vertex_normals(self.meshes[index])
        return self._normals[index]

    def cast(self, origins: FloatArray, directions: FloatArray) -> dict[str, npt.NDArray[Any]]:
        return _cast(self._scene, origins, directions)

    def cast_view(
        self,
        origins: FloatArray,
        directions: FloatArray,
        intrinsics: FloatArray,
        resolution: tuple[int, int],
        pose: FloatArray,
    ) -> dict[str, npt.NDArray[Any]]:
        """The triangle each ray of a camera meets (``geometry_ids``, ``primitive_ids``: what :meth:`cast` returns),
        casting only the rays that may meet more than the curtain (``render_exact.cast_view``); the rays are
        :func:`camera_rays` of ``intrinsics``, ``resolution`` and ``pose``."""
        from softprop_data.simulate.render_exact import cast_view

        return cast_view(self, origins, directions, intrinsics, resolution, pose)

    def cast_inside(self, origins: FloatArray, directions: FloatArray) -> dict[str, npt.NDArray[Any]]:
        """Rays from inside the body: occluders pressing into it must not get in the way."""
        if self.occluder_geometry < 0:
            return self.cast(origins, directions)
        if self._body_only is None:
            self._body_only = _scene(self.meshes[:1])
        return _cast(self._body_only, origins, directions)

    def cast_without_occluders(self, origins: FloatArray, directions: FloatArray) -> dict[str, npt.NDArray[Any]]:
        if self._without_occluders is None:
            self._without_occluders = _scene(self.meshes[: self.occluder_geometry])
        return _cast(self._without_occluders, origins, directions)


def render_internal(
    scene: FrameScene,
    colors: npt.NDArray[np.uint8],
    cameras: list[tuple[FloatArray, tuple[int, int], FloatArray]],
    rng: np.random.Generator,
    light_range_mm: float,
    exact: bool = False,
) -> list[npt.NDArray[np.uint8]]:
    """What each internal camera (intrinsics, resolution, T_body_camera) sees of the painted inner surface.

    ``exact`` (v2): distances, barycentrics and normals recomputed in float64 from the hit
    triangles (:func:`~softprop_data.simulate.kinect.exact_hits`), the same on every CPU.
    """
    rays = [camera_rays(intrinsics, width, height, pose) for intrinsics, (width, height), pose in cameras]
    origins = np.concatenate([ray[0] for ray in rays])
    directions = np.concatenate([ray[1] for ray in rays])
    ray_z = np.concatenate([ray[2] for ray in rays])
    hits = scene.cast_inside(origins, directions)
    if exact:
        hits = exact_hits(scene.meshes[:1], hits, origins, directions, normals=scene.normals)
        from softprop_data.simulate.render_exact import exposed_inside

        return exposed_inside(scene, colors, cameras, rng, light_range_mm, hits, directions, ray_z)
    hit = hits["geometry_ids"] == 0
    faces = scene.body.faces
    image = np.zeros((len(origins), 3))
    albedo = _interpolate(colors.astype(np.float64), faces, hits["primitive_ids"][hit], hits["primitive_uvs"][hit])
    facing = np.abs(np.einsum("ij,ij->i", hits["primitive_normals"][hit], directions[hit]))
    distance = hits["t_hit"][hit]
    light = (0.35 + 0.65 * facing) / (1.0 + (distance / light_range_mm) ** 2) * ray_z[hit]
    image[hit] = albedo * light[:, None] * 1.6
    images = []
    start = 0
    for _, (width, height), _ in cameras:
        block = image[start : start + width * height] * rng.normal(1.0, 0.02)  # exposure jitter per camera
        shot = np.sqrt(np.maximum(block, 0.0) / 32.0)
        block += rng.normal(0.0, 1.0, block.shape) * (1.0 + shot)
        images.append(np.clip(block, 0.0, 255.0).astype(np.uint8).reshape(height, width, 3))
        start += width * height
    return images


def _shade(
    scene: FrameScene,
    outer_color: tuple[int, int, int],
    geometry: npt.NDArray[np.int64],
    facing: npt.NDArray[Any],
    origins: FloatArray,
    directions: FloatArray,
    distance: npt.NDArray[np.float64],
    primitives: npt.NDArray[Any],
    pixel_angle: float,
) -> npt.NDArray[np.float32]:
    """The colour each ray sees: body, curtain, gloves or tags, lit by a head-light (the curtain is flat).

    ``pixel_angle`` (radians per pixel) sizes each pixel's footprint on the tags.
    """
    on_background = geometry == 1
    color = np.full((len(geometry), 3), 25.0, dtype=np.float32)
    color[geometry == 0] = outer_color
    color[on_background] = CURTAIN_GREEN
    if scene.occluder_geometry >= 0:
        color[geometry == scene.occluder_geometry] = GLOVE_BLUE
    on_tag = geometry == scene.tag_geometry
    if scene.tags is not None and np.any(on_tag):
        points = origins[on_tag] + directions[on_tag] * distance[on_tag, None]
        footprint = distance[on_tag] * pixel_angle / np.maximum(facing[on_tag], 0.2)
        color[on_tag] = tag_colors(
            points, primitives[on_tag] // 2, footprint, scene.tags, scene.tag_ids, scene.tag_poses
        )
    light = np.where(on_background, np.float32(1.0), 0.45 + 0.55 * facing.astype(np.float32))
    color *= light[:, None]
    return color


def _pixel_classes(
    scene: FrameScene,
    geometry: npt.NDArray[np.int64],
    origins: FloatArray,
    directions: FloatArray,
    tags_occlude: bool = False,
) -> npt.NDArray[np.uint8]:
    """Each pixel's :class:`PixelClass` from the first hit of its ray (-1: nothing), exactly.

    BODY where the first hit is the body or a tag, whether or not the sensor returned a depth
    there; OCCLUDER where it is an occluder (hand, forearm, tool) and the body lies behind it (the
    same ray, cast without the occluders, hits the body or a tag); BACKGROUND otherwise: the
    curtain, nothing, or an occluder with no body behind it. ``tags_occlude`` (v2): the tag plates
    are rigid boards on the body, not its surface: their pixels are OCCLUDER.
    """
    tag_is_body = scene.tag_geometry >= 0 and not tags_occlude
    body_ids = [0, scene.tag_geometry] if tag_is_body else [0]
    classes = np.full(len(geometry), PixelClass.BACKGROUND, dtype=np.uint8)
    classes[np.isin(geometry, body_ids)] = PixelClass.BODY
    if scene.occluder_geometry >= 0:
        in_front = np.flatnonzero(geometry == scene.occluder_geometry)
        behind = scene.cast_without_occluders(origins[in_front], directions[in_front])["geometry_ids"].astype(np.int64)
        hides_body = np.isin(behind, [0] if scene.tag_geometry < 0 else [0, scene.tag_geometry])
        classes[in_front[hides_body]] = PixelClass.OCCLUDER
    if scene.tag_geometry >= 0 and tags_occlude:
        classes[geometry == scene.tag_geometry] = PixelClass.OCCLUDER
    return classes


def render_external(
    scene: FrameScene,
    outer_color: tuple[int, int, int],
    intrinsics: FloatArray,
    resolution: tuple[int, int],
    world_view: FloatArray,
    rng: np.random.Generator,
    noise: KinectNoise,
    max_points: int,
    with_classes: bool = False,
    kinect: KinectModel | None = None,
    cloud_only: bool = False,
) -> ExternalRender:
    """One Kinect-like capture of the scene from the view T_world_view.

    ``with_classes`` also classifies every depth pixel (:func:`_pixel_classes`); it casts rays again
    but draws nothing from ``rng``, so the capture itself is the same with or without it.
    ``kinect`` (v2): the sensor model of :class:`KinectModel` and exact hit geometry instead of
    ``noise`` and Embree's distances (:func:`_render_external_v2`); None keeps v1 as it was. ``cloud_only`` (v2):
    the depth image is not wanted, only the cloud and the pixel classes (a dataset's frame), so the projector's
    shadow is tested only at the body's pixels and their 8 neighbours, all that the cloud and its curation read of
    the depth; elsewhere ``depth`` may then hold a return that the shadow would have removed.
    """
    if kinect is not None:
        return _render_external_v2(
            scene, outer_color, intrinsics, resolution, world_view, rng, kinect, max_points, with_classes, cloud_only
        )
    width, height = resolution
    body_view = np.linalg.inv(scene.world_body) @ world_view
    origins, directions, ray_z = camera_rays(intrinsics, width, height, body_view)
    hits = scene.cast(origins, directions)
    geometry = hits["geometry_ids"].astype(np.int64)
    geometry[hits["geometry_ids"] == _MISS] = -1
    distance = np.where(geometry >= 0, hits["t_hit"].astype(np.float64), 0.0)
    z_true = distance * ray_z

    facing = np.abs(np.einsum("ij,ij->i", hits["primitive_normals"], directions))
    z_noisy = z_true + rng.standard_normal(z_true.shape) * (noise.base_sigma_mm + noise.quadratic_sigma * z_true**2)
    step = np.maximum(1.0, noise.step_quadratic * z_noisy**2)
    z_quantised = np.round(z_noisy / step) * step
    valid = (geometry >= 0) & (facing > noise.grazing_cos) & (rng.random(z_true.shape) > noise.dropout)
    valid &= (z_quantised > 0) & (z_quantised < noise.max_range_mm)
    depth = np.where(valid, np.round(z_quantised), 0).astype(np.uint16)

    pixel_angle = 1.0 / float(intrinsics[0, 0])
    color = _shade(
        scene, outer_color, geometry, facing, origins, directions, distance, hits["primitive_ids"], pixel_angle
    )
    rays = (origins, directions)
    return _capture(
        scene, rays, resolution, geometry, valid, depth, color, intrinsics, body_view, rng, max_points, with_classes
    )


def _render_external_v2(
    scene: FrameScene,
    outer_color: tuple[int, int, int],
    intrinsics: FloatArray,
    resolution: tuple[int, int],
    world_view: FloatArray,
    rng: np.random.Generator,
    model: KinectModel,
    max_points: int,
    with_classes: bool,
    cloud_only: bool = False,
) -> ExternalRender:
    """The v2 capture: only Embree's hit triangles are used; every quantity is recomputed in float64
    and rounded (depth to mm, colour to uint8) from there, so the same seed gives the same capture on
    any CPU except where a ray passes exactly through a shared edge (docs/simulator.md)."""
    from softprop_data.simulate.render_exact import shade_view
    from softprop_data.simulate.render_kernels import hit_points  # numba: on first use

    width, height = resolution
    body_view = np.linalg.inv(scene.world_body) @ world_view
    origins, directions, ray_z = camera_rays(intrinsics, width, height, body_view)
    found = scene.cast_view(origins, directions, intrinsics, resolution, body_view)
    hits = exact_hits(scene.meshes, found, origins, directions, normals=scene.normals)
    geometry = hits["geometry_ids"].astype(np.int64)
    geometry[hits["geometry_ids"] == _MISS] = -1
    hit = geometry >= 0
    distance = np.where(hit, hits["t_hit"], 0.0)
    facing = np.abs(dot_rows(hits["primitive_normals"], directions))

    projector = transform_points(body_view, np.array([model.projector_offset_mm], dtype=np.float64))[0]
    lit = hit & _body_neighbourhood(geometry == 0, resolution) if cloud_only else hit
    directions = np.ascontiguousarray(directions, dtype=np.float64)
    points = hit_points(np.ascontiguousarray(origins[0], dtype=np.float64), directions, distance, np.flatnonzero(lit))
    shadowed = np.zeros(len(geometry), dtype=bool)
    triangles = (hits["geometry_ids"][lit], hits["primitive_ids"][lit])
    shadowed[lit] = projector_shadow(scene.cast, scene.meshes, points, triangles, projector, model.shadow_tolerance_mm)
    depth, valid = kinect_depth(distance * ray_z, facing, hit, shadowed, resolution, rng, model)

    pixel_angle = 1.0 / float(intrinsics[0, 0])
    palette = np.array([[25.0, 25.0, 25.0], outer_color, CURTAIN_GREEN, GLOVE_BLUE], dtype=np.float64)
    primitives = hits["primitive_ids"]
    color = shade_view(scene, palette, geometry, facing, origins, directions, distance, primitives, pixel_angle)
    rays = (origins, directions)
    measured = (resolution, geometry, valid, depth, color, intrinsics, body_view, rng, max_points, with_classes)
    return _capture(scene, rays, *measured, curated=True)


def _body_neighbourhood(body: npt.NDArray[np.bool_], resolution: tuple[int, int]) -> npt.NDArray[np.bool_]:
    """The body's pixels and their 8 neighbours (flat): the depth that a v2 cloud and its curation read (the
    jump-edge test compares each body pixel with its 8 neighbours; the rest is the body's own pixels)."""
    width, height = resolution
    padded = np.pad(body.reshape(height, width), 1)
    near = np.zeros((height, width), dtype=bool)
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            near |= padded[dr : dr + height, dc : dc + width]
    return near.reshape(-1)


def _capture(
    scene: FrameScene,
    rays: tuple[FloatArray, FloatArray],
    resolution: tuple[int, int],
    geometry: npt.NDArray[np.int64],
    valid: npt.NDArray[np.bool_],
    depth: npt.NDArray[np.uint16],
    color: npt.NDArray[np.float32],
    intrinsics: FloatArray,
    body_view: FloatArray,
    rng: np.random.Generator,
    max_points: int,
    with_classes: bool,
    curated: bool = False,
) -> ExternalRender:
    """What both Kinect models make of a shaded, measured view (flat per-pixel arrays): colour noise, the body's
    points from its valid depth pixels (at most ``max_points``), and the pixel classes when asked for.

    ``curated`` (v2) makes the cloud a curator's (``simulate.curation``): the tag plates left out (rigid boards,
    masked by their detected pose; their pixels are OCCLUDER), mixed pixels at depth edges and outliers dropped.
    Body pixels without a point in the cloud (dropped so, or with no return: the projector's shadow, grazing
    angles, dropouts) are UNKNOWN: nothing was measured there, so nothing can be scored there."""
    width, height = resolution
    if curated:  # v2: compiled, numpy's float32 operations
        from softprop_data.simulate.render_kernels import expose_view  # numba: on first use

        color_image = expose_view(color, rng.standard_normal((len(color), 1), dtype=np.float32))
    else:
        color += rng.standard_normal((len(color), 1), dtype=np.float32) * np.float32(2.0)
        color_image = np.clip(color, 0.0, 255.0, out=color).astype(np.uint8)
    seen = ((geometry == 0) | ((geometry == scene.tag_geometry) & (not curated))) & valid
    columns, rows = _pixel_grid(width, height)
    z = depth.astype(np.float64)[seen]  # back-projected only where the body was seen
    camera_points = np.column_stack(
        [
            (columns[seen] - intrinsics[0, 2]) / intrinsics[0, 0] * z,
            (rows[seen] - intrinsics[1, 2]) / intrinsics[1, 1] * z,
            z,
        ]
    )
    visible = seen
    if curated:
        from softprop_data.simulate.curation import curated_pixels  # cv2 and the k-d tree: only for v2 views

        visible = curated_pixels(depth.reshape(height, width), seen, camera_points, intrinsics)
        camera_points = camera_points[visible[seen]]
    points_body = transform_points(body_view, camera_points).astype(np.float32)
    point_colors = color_image[visible]
    if len(points_body) > max_points:
        keep = np.sort(rng.choice(len(points_body), size=max_points, replace=False))
        points_body, point_colors = points_body[keep], point_colors[keep]
    pixel_class = None
    if with_classes:
        classes = _pixel_classes(scene, geometry, *rays, tags_occlude=curated)
        if curated:
            classes[~visible & (classes == PixelClass.BODY)] = PixelClass.UNKNOWN
        pixel_class = classes.reshape(height, width)
    return ExternalRender(
        depth=depth.reshape(height, width),
        color=color_image.reshape(height, width, 3),
        visibility=visible.reshape(height, width),
        points_body=points_body,
        point_colors=point_colors,
        pixel_class=pixel_class,
    )
