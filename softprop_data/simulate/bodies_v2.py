"""Generation-2 bodies (v2 presets): the v1 bodies, moved by a session's ``Programme`` instead of sinusoids.

- ``balloon``: 1 to 3 contacts at once (a palm, a fingertip or a flat tool), anywhere the operator
  reaches, each pressing up to ~30% of the radius, releasing and sliding; a squash along the
  session's own axis. The contacts occlude the outside view.
- ``toy``: the v1 toy with a head; arms with 3 rotations and a bend, legs with 2 and a bend, the head
  with 3, squeezes of the torso and head, the whole toy held and turned. **Each internal camera rides
  its part**: ``Deformed.cameras`` is each camera's pose this frame, carried by its part's rotation
  (and bend), so a limb camera's image tells that limb's shape, as in the DeepSoRo rig.
- ``finger``: bending with pressure, twisting about its length, a lateral bend, and an external
  probe pressing on it (an occluder).

``pose(state, params)`` takes a programme's channel values at one instant and its session draws.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from softprop_data.simulate.bodies import (
    Balloon,
    CameraMount,
    Deformed,
    Finger,
    SoftBody,
    Toy,
    concatenate_meshes,
    limb_frame,
)
from softprop_data.simulate.geometry import axis_angle, look_at, rigid, rotate_about
from softprop_data.simulate.meshes import TriangleMesh, capsule, ellipsoid, sphere

__all__ = ["BalloonV2", "FingerV2", "ToyV2", "make_body_v2"]

FloatArray = npt.NDArray[np.floating[Any]]
State = dict[str, npt.NDArray[np.float64]]


def _direction(azimuth: float, elevation: float) -> FloatArray:
    return np.array([np.cos(elevation) * np.sin(azimuth), -np.cos(elevation) * np.cos(azimuth), np.sin(elevation)])


def _oriented(mesh: TriangleMesh, direction: FloatArray, origin: FloatArray) -> TriangleMesh:
    """``mesh`` (built along +z) turned so that its +z is ``direction``, then moved to ``origin``."""
    axis, first, second = limb_frame(direction)
    return TriangleMesh(mesh.vertices @ np.column_stack([first, second, axis]).T + origin, mesh.faces)


class BalloonV2(Balloon):
    CONTACT_RADIUS: ClassVar[dict[str, float]] = {"palm": 45.0, "fingertip": 12.0}
    TOOL_RADIUS = 70.0
    MIN_ELEVATION, MAX_ELEVATION = -0.55, 1.25  # the neck and its stand are below

    def _tie_robust_paint(self) -> bool:
        return True

    def _build(self) -> None:
        super()._build()
        self.dof = 3 * 3 + 1
        self._fingertip = sphere(self.CONTACT_RADIUS["fingertip"], rings=8, segments=12)
        self._finger = capsule(150.0, 10.0, rings=10, segments=12)
        self._plate = ellipsoid((self.TOOL_RADIUS, self.TOOL_RADIUS, 5.0), rings=8, segments=24)
        self._handle = capsule(200.0, 11.0, rings=10, segments=12)

    def pose(self, state: State, params: dict[str, Any]) -> Deformed:
        axis = np.asarray(params["squash_axis"], dtype=np.float64)
        squash = 0.10 * (float(state["squash"][0]) + 1.0) / 2.0
        along = self.rest.vertices @ axis
        vertices = (self.rest.vertices - np.outer(along, axis)) / np.sqrt(1.0 - squash)
        vertices = vertices + np.outer(along * (1.0 - squash), axis)
        occluders, depths = [], []
        for index, contact in enumerate(params["contacts"]):
            press = float(state["press"][index])
            slide = state["slide"][2 * index : 2 * index + 2]
            azimuth = contact["home_azimuth"] + contact["slide_rad"] * float(slide[0])
            elevation = np.clip(
                contact["home_elevation"] + 0.7 * contact["slide_rad"] * float(slide[1]),
                self.MIN_ELEVATION,
                self.MAX_ELEVATION,
            )
            direction = _direction(azimuth, elevation)
            depth = contact["max_depth_fraction"] * self.RADIUS * max(0.0, press)
            gap = 30.0 * max(0.0, -press)  # a released contact hovers off the skin
            depths.append(depth)
            vertices, mesh = self._contact(vertices, contact["kind"], direction, depth, gap)
            occluders.append(mesh)
        vertices = vertices * (1.0 + 0.0003 * sum(depths))  # the squeezed air bulges the rest out
        mesh, _ = concatenate_meshes(occluders)
        return Deformed(vertices, mesh)

    def _contact(
        self, vertices: FloatArray, kind: str, direction: FloatArray, depth: float, gap: float
    ) -> tuple[FloatArray, TriangleMesh]:
        radius = self.CONTACT_RADIUS.get(kind, self.TOOL_RADIUS)
        unit = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
        angle = np.arccos(np.clip(unit @ direction, -1.0, 1.0))
        width = 1.1 * radius / self.RADIUS + 0.2
        vertices = vertices - unit * (0.7 * depth * np.exp(-((angle / width) ** 2)))[:, None]
        surface = float(np.max(vertices @ direction))
        if kind == "tool":  # a flat paddle: everything beyond its plane is flattened onto it
            plane = surface - 0.3 * depth + gap
            height = vertices @ direction
            lateral = np.linalg.norm(vertices - np.outer(height, direction), axis=1)
            inside = (height > plane) & (lateral < self.TOOL_RADIUS)
            vertices[inside] -= np.outer(height[inside] - plane, direction)
            plate = _oriented(self._plate, direction, direction * (plane + 5.0))
            handle = _oriented(self._handle, direction, direction * (plane + 20.0))
            mesh, _ = concatenate_meshes([plate, handle])
            return vertices, mesh
        centre = direction * (surface + radius - 0.3 * depth + gap)
        offset = vertices - centre
        distance = np.linalg.norm(offset, axis=1)
        inside = distance < radius
        vertices[inside] = centre + offset[inside] / distance[inside, None] * radius
        if kind == "palm":
            return vertices, self._place_hand(centre, direction)
        tip = TriangleMesh(self._fingertip.vertices + centre, self._fingertip.faces)
        mesh, _ = concatenate_meshes([tip, _oriented(self._finger, direction, centre + direction * 8.0)])
        return vertices, mesh


class ToyV2(Toy):
    HEAD_CENTRE = np.array([0.0, 0.0, 238.0])
    HEAD_AXES = (62.0, 55.0, 46.0)
    NECK = np.array([0.0, 0.0, 196.0])
    SQUEEZE_HEIGHT = 70.0
    ARM_TWIST = 0.6
    HEAD_RANGE = (0.35, 0.6, 0.25)  # nod, turn, tilt (radians)

    def _tie_robust_paint(self) -> bool:
        return True

    def _build(self) -> None:
        super()._build()
        self.dof = 4 + 4 + 3 + 3 + 3 + 3
        self.size_mm = 480.0
        head = ellipsoid(self.HEAD_AXES, rings=24, segments=32)
        self.rest, self.part_of_vertex = concatenate_meshes(
            [*self._parts(), TriangleMesh(head.vertices + self.HEAD_CENTRE, head.faces)]
        )
        camera = look_at(self.HEAD_CENTRE, self.HEAD_CENTRE + np.array([0.0, 1.0, -0.1]))
        self.cameras = [*self.cameras, CameraMount("head", camera, 110.0)]
        self.limbs = [
            type(limb)(limb.name, limb.joint, limb.axis, limb.length, limb.radius, limb.max_angle * 1.3, limb.max_bend)
            for limb in self.limbs
        ]

    def _parts(self) -> list[TriangleMesh]:
        parts = []
        for index in range(int(self.part_of_vertex.max()) + 1):
            selected = np.flatnonzero(self.part_of_vertex == index)
            lookup = np.full(len(self.rest.vertices), -1, dtype=np.int64)
            lookup[selected] = np.arange(len(selected))
            faces = self.rest.faces[np.isin(self.rest.faces[:, 0], selected)]
            parts.append(TriangleMesh(self.rest.vertices[selected], lookup[faces].astype(np.int32)))
        return parts

    def pose(self, state: State, params: dict[str, Any]) -> Deformed:
        vertices = self.rest.vertices.copy()
        cameras = [mount.pose for mount in self.cameras]
        squeeze = np.maximum(state["squeeze"], 0.0)
        torso = self.part_of_vertex == 0
        local = vertices[torso] - self.TORSO_CENTRE
        weight = np.exp(-(((local[:, 2] - self.SQUEEZE_HEIGHT + 45.0) / 80.0) ** 2))
        local[:, 0] *= 1.0 - 0.16 * squeeze[0] * weight
        local[:, 1] *= 1.0 - 0.16 * squeeze[1] * weight
        local[:, 2] *= 1.0 + 0.04 * (squeeze[0] + squeeze[1]) * weight
        vertices[torso] = local + self.TORSO_CENTRE
        for index, limb in enumerate(self.limbs):
            values = state[limb.name]
            swing, raise_, bend = float(values[0]), float(values[1]), float(values[-1])
            twist = float(values[2]) if len(values) == 4 else 0.0
            axis, first, second = limb_frame(limb.axis)
            rotation = (
                axis_angle(first, swing * limb.max_angle)
                @ axis_angle(second, raise_ * limb.max_angle)
                @ axis_angle(axis, twist * self.ARM_TWIST)
            )
            selected = self.part_of_vertex == index + 1
            points = vertices[selected]
            along = np.clip((points - limb.joint) @ axis, 0.0, None)
            points = rotate_about(points, first, bend * limb.max_bend * along / limb.length, limb.joint)
            vertices[selected] = (points - limb.joint) @ rotation.T + limb.joint
            camera_along = float((cameras[index + 1][:3, 3] - limb.joint) @ axis)
            carried = _about(rotation, limb.joint) @ _about(
                axis_angle(first, bend * limb.max_bend * camera_along / limb.length), limb.joint
            )
            cameras[index + 1] = carried @ cameras[index + 1]
        head = self.part_of_vertex == 5
        nod, turn, tilt = (float(value) * limit for value, limit in zip(state["head"], self.HEAD_RANGE, strict=True))
        local = vertices[head] - self.HEAD_CENTRE
        local *= np.array([1.0 - 0.2 * squeeze[2], 1.0, 1.0 + 0.08 * squeeze[2]])
        rotation = (
            axis_angle(np.array([0.0, 0.0, 1.0]), turn)
            @ axis_angle(np.array([1.0, 0.0, 0.0]), nod)
            @ axis_angle(np.array([0.0, 1.0, 0.0]), tilt)
        )
        vertices[head] = (local + self.HEAD_CENTRE - self.NECK) @ rotation.T + self.NECK
        cameras[5] = _about(rotation, self.NECK) @ cameras[5]
        return Deformed(vertices, cameras=tuple(cameras))

    def world_pose(self, motion: FloatArray) -> FloatArray:
        """Held and turned by hand: further than v1's toy moves."""
        translation = np.array([90.0 * motion[0], 60.0 * motion[1], 40.0 * motion[2]])
        rotation = (
            axis_angle(np.array([0.0, 0.0, 1.0]), 1.1 * motion[3])
            @ axis_angle(np.array([1.0, 0.0, 0.0]), 0.35 * motion[4])
            @ axis_angle(np.array([0.0, 1.0, 0.0]), 0.35 * motion[5])
        )
        return rigid(rotation, translation)


def _about(rotation: FloatArray, centre: FloatArray) -> FloatArray:
    """The rigid transform rotating by ``rotation`` about the point ``centre``."""
    return rigid(rotation, centre - rotation @ centre)


class FingerV2(Finger):
    PROBE_RADIUS = 7.0
    MAX_DENT = 0.3 * Finger.HEIGHT
    MAX_TWIST = 0.6  # radians at the tip
    MAX_LATERAL = 0.3  # radians at the tip

    def _tie_robust_paint(self) -> bool:
        return True

    def _build(self) -> None:
        super()._build()
        self.dof = 6
        self._probe = sphere(self.PROBE_RADIUS, rings=8, segments=12)
        self._rod = capsule(90.0, 5.0, rings=8, segments=10)

    def pose(self, state: State, params: dict[str, Any]) -> Deformed:
        pressure = (float(state["pressure"][0]) + 1.0) / 2.0
        press, along_state, around_state = (float(value) for value in state["contact"])
        low, high = params["contact_along_range"]
        along_at = self.LENGTH * (low + (high - low) * (along_state + 1.0) / 2.0)
        side_angle = params["contact_side_rad"] + 0.4 * around_state
        normal = np.array([0.0, np.sin(side_angle), np.cos(side_angle)])
        depth = self.MAX_DENT * max(0.0, press)
        gap = 12.0 * max(0.0, -press)
        rest = self.rest.vertices
        section = rest[:, 1:] / np.maximum(np.linalg.norm(rest[:, 1:], axis=1, keepdims=True), 1e-9)
        facing = np.clip(section @ normal[1:], 0.0, None) ** 4
        dent = depth * facing * np.exp(-(((rest[:, 0] - along_at) / 6.0) ** 2))
        points = rest - dent[:, None] * normal
        surface = along_at * np.array([1.0, 0.0, 0.0]) + normal * float(
            np.max(rest[np.abs(rest[:, 0] - along_at) < 3.0] @ normal)
        )
        contact = np.array([surface - depth * normal, surface - depth * normal + 10.0 * normal])
        bent = self._bend(
            np.concatenate([points, contact]), pressure, float(state["twist"][0]), float(state["lateral"][0])
        )
        vertices, (tip, outward) = bent[: len(rest)], bent[len(rest) :]
        direction = (outward - tip) / np.linalg.norm(outward - tip)
        centre = tip + direction * (self.PROBE_RADIUS + gap)
        probe = TriangleMesh(self._probe.vertices + centre, self._probe.faces)
        mesh, _ = concatenate_meshes([probe, _oriented(self._rod, direction, centre + direction * 4.0)])
        return Deformed(vertices, mesh)

    def _bend(self, points: FloatArray, pressure: float, twist: float, lateral: float) -> FloatArray:
        along, side, offset = points[:, 0], points[:, 1], points[:, 2]
        fraction = np.clip(along, 0.0, self.LENGTH) / self.LENGTH
        angle = twist * self.MAX_TWIST * fraction  # the section turns about the length
        side, offset = side * np.cos(angle) - offset * np.sin(angle), side * np.sin(angle) + offset * np.cos(angle)
        ridges = 1.0 + 0.25 * pressure * np.clip(np.sin(2.0 * np.pi * along / 12.5), 0.0, None) * (offset < 0)
        offset = offset * ridges
        curvature = max(pressure * self.MAX_BEND / self.LENGTH, 1e-9)
        radius = 1.0 / curvature
        arc = np.clip(along, 0.0, self.LENGTH) * curvature
        overshoot = along - np.clip(along, 0.0, self.LENGTH)
        x = (radius - offset) * np.sin(arc) + overshoot * np.cos(arc)
        z = radius - (radius - offset) * np.cos(arc) + overshoot * np.sin(arc)
        bent = np.column_stack([x, side, z])
        lateral_angle = lateral * self.MAX_LATERAL * fraction  # a sideways bend, growing along the length
        return rotate_about(bent, np.array([0.0, 0.0, 1.0]), lateral_angle, np.zeros(3))


BODIES_V2: dict[str, type[SoftBody]] = {"balloon": BalloonV2, "toy": ToyV2, "finger": FingerV2}


def make_body_v2(name: str, seed: int) -> SoftBody:
    return BODIES_V2[name](seed)
