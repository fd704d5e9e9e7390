"""The three simulated soft bodies: deformable triangle meshes, deterministic given a seed.

- ``balloon``: a 250 mm sphere squashed globally and dented by 1 to 3 spherical "hands"
  (compliant deformation); the hands and forearms also occlude the outside camera.
- ``toy``: a 400 mm Baymax-like body of five parts (torso, two arms, two legs) whose limbs
  rotate at shoulders and hips and bend (free deformation); the whole body moves in the world
  and carries four tag36h11 markers on its belly.
- ``finger``: a 100 mm PneuNet-like actuator bending along a constant-curvature arc with
  pressure (free deformation), with a camera at its base looking along the channel.

Every body works in its own body frame (mm). ``deform(u)`` takes the deformation state as a
vector ``u`` in [-1, 1]^dof and returns the deformed vertices (same topology as ``rest``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.simulate.geometry import axis_angle, look_at, rigid, rotate_about
from softprop_data.simulate.meshes import TriangleMesh, capsule, ellipsoid, paint_patches, rounded_box_tube, sphere
from softprop_data.simulate.motion import Operator

__all__ = [
    "BODIES",
    "Balloon",
    "CameraMount",
    "Deformed",
    "Finger",
    "SoftBody",
    "TagSpec",
    "Toy",
    "concatenate_meshes",
    "limb_frame",
    "make_body",
]

FloatArray = npt.NDArray[np.floating[Any]]
BodyName = Literal["balloon", "toy", "finger"]


@dataclass(frozen=True)
class CameraMount:
    """An internal camera fixed in the body frame: T_body_camera and its horizontal field of view."""

    name: str
    pose: FloatArray
    fov_deg: float


@dataclass(frozen=True)
class TagSpec:
    """Fiducial tags on the body: tag36h11 ids and T_body_tag (OpenCV marker axes: x right, y up, z out)."""

    family: str
    size_mm: float  # edge of the black border square
    poses: dict[int, FloatArray]


@dataclass(frozen=True)
class Deformed:
    vertices: FloatArray  # (V, 3) body frame
    occluders: TriangleMesh | None = None  # hands and forearms, body frame
    cameras: tuple[FloatArray, ...] | None = None  # v2: T_body_camera of each internal camera this frame


def concatenate_meshes(meshes: list[TriangleMesh]) -> tuple[TriangleMesh, npt.NDArray[np.int32]]:
    vertices, faces, parts = [], [], []
    offset = 0
    for index, mesh in enumerate(meshes):
        vertices.append(mesh.vertices)
        faces.append(mesh.faces + offset)
        parts.append(np.full(len(mesh.vertices), index, dtype=np.int32))
        offset += len(mesh.vertices)
    return TriangleMesh(np.concatenate(vertices), np.concatenate(faces).astype(np.int32)), np.concatenate(parts)


@dataclass
class SoftBody(ABC):
    """A deformable body with internal cameras, painted inside with seeded colour patches."""

    seed: int
    name: BodyName = field(init=False)
    size_mm: float = field(init=False)
    deformation: Literal["free", "compliant"] = field(init=False)
    dof: int = field(init=False)
    moves_in_world: bool = field(init=False, default=False)
    outer_color: tuple[int, int, int] = field(init=False, default=(230, 230, 230))
    rest: TriangleMesh = field(init=False)
    part_of_vertex: npt.NDArray[np.int32] = field(init=False)
    cameras: list[CameraMount] = field(init=False)
    tags: TagSpec | None = field(init=False, default=None)
    inner_colors: npt.NDArray[np.uint8] = field(init=False)

    def __post_init__(self) -> None:
        self._build()
        self.inner_colors = paint_patches(
            self.rest.vertices,
            np.random.default_rng([self.seed, 7]),
            patches=self._patches(),
            tie_robust=self._tie_robust_paint(),
        )

    @abstractmethod
    def _build(self) -> None: ...

    def _patches(self) -> int:
        return 80

    def _tie_robust_paint(self) -> bool:
        """Generation 2 bodies paint ties the same on every CPU; generation 1 keeps its published colours."""
        return False

    @abstractmethod
    def deform(self, state: FloatArray, operator: Operator) -> Deformed: ...

    def world_pose(self, motion: FloatArray) -> FloatArray:
        """T_world_body; static bodies stay at the identity (the body frame is the rig frame)."""
        return np.eye(4)

    @abstractmethod
    def view_poses(self, count: int) -> list[FloatArray]:
        """T_world_view for 1 or 2 outside depth cameras."""

    def background(self) -> TriangleMesh:
        """A green curtain behind the body, in the world frame (faces the first view)."""
        first = self.view_poses(1)[0]
        forward = first[:3, 2]
        centre = first[:3, 3] + forward * (np.linalg.norm(first[:3, 3]) + 700.0)
        right, down = first[:3, 0], first[:3, 1]
        half = 2500.0
        corners = np.array(
            [centre + sx * half * right + sy * half * down for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        return TriangleMesh(corners, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))


def limb_frame(axis: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The unit ``axis`` and two unit vectors across it (copies of one computation per axis: a limb's every
    frame asks for the same)."""
    axis = np.asarray(axis)
    key = (axis.dtype.str, axis.shape, axis.tobytes())
    if key not in _LIMB_FRAMES:
        if len(_LIMB_FRAMES) > 256:
            _LIMB_FRAMES.clear()
        _LIMB_FRAMES[key] = _limb_frame(axis)
    found = _LIMB_FRAMES[key]
    return found[0].copy(), found[1].copy(), found[2].copy()


_LIMB_FRAMES: dict[tuple[str, tuple[int, ...], bytes], tuple[FloatArray, FloatArray, FloatArray]] = {}


def _limb_frame(axis: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    axis = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first)
    return axis, first, np.cross(axis, first)


class Balloon(SoftBody):
    """A latex balloon of 250 mm diameter; its camera sits in the neck, looking up."""

    RADIUS = 125.0
    HAND_RADIUS = 45.0
    MAX_PRESS = 45.0
    HAND_AZIMUTHS = (-1.1, 1.1, 0.0)  # radians around z; 0 faces the first Kinect (-y)

    def _build(self) -> None:
        self.name, self.size_mm, self.deformation, self.dof = "balloon", 2 * self.RADIUS, "compliant", 10
        self.outer_color = (205, 60, 55)
        self.rest = sphere(self.RADIUS, rings=40, segments=64)
        self.part_of_vertex = np.zeros(len(self.rest.vertices), dtype=np.int32)
        self.cameras = [
            CameraMount("cam0", look_at(np.array([0.0, 0.0, -105.0]), np.zeros(3), np.array([0.0, 1.0, 0.0])), 120.0)
        ]
        self._hand = sphere(self.HAND_RADIUS, rings=12, segments=16)
        self._forearm = capsule(220.0, 32.0, rings=14, segments=16)

    def _hand_direction(self, index: int, azimuth_state: float, elevation_state: float) -> FloatArray:
        azimuth = self.HAND_AZIMUTHS[index] + 0.6 * azimuth_state
        elevation = 0.35 + 0.4 * elevation_state
        return np.array([np.cos(elevation) * np.sin(azimuth), -np.cos(elevation) * np.cos(azimuth), np.sin(elevation)])

    def deform(self, state: FloatArray, operator: Operator) -> Deformed:
        squash = 0.12 * operator.amplitude * (state[0] + 1.0) / 2.0
        vertices = self.rest.vertices * np.array([1.0, 1.0, 1.0 - squash]) / np.array([np.sqrt(1 - squash)] * 2 + [1.0])
        occluders = []
        presses = []
        for hand in range(operator.hands):
            press_state, azimuth_state, elevation_state = state[1 + 3 * hand : 4 + 3 * hand]
            direction = self._hand_direction(hand, azimuth_state, elevation_state)
            press = self.MAX_PRESS * operator.amplitude * max(0.0, press_state)
            gap = 30.0 * max(0.0, -press_state)  # a released hand hovers away from the skin
            presses.append(press)
            unit = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
            angle = np.arccos(np.clip(unit @ direction, -1.0, 1.0))
            vertices = vertices - unit * (0.7 * press * np.exp(-((angle / 0.38) ** 2)))[:, None]
            surface = float(np.max(vertices @ direction))
            centre = direction * (surface + self.HAND_RADIUS - 0.3 * press + gap)
            offset = vertices - centre
            distance = np.linalg.norm(offset, axis=1)
            inside = distance < self.HAND_RADIUS
            vertices[inside] = centre + offset[inside] / distance[inside, None] * self.HAND_RADIUS
            occluders.append(self._place_hand(centre, direction))
        vertices = vertices * (1.0 + 0.0004 * sum(presses))  # the squeezed air bulges the rest out
        mesh, _ = concatenate_meshes(occluders) if occluders else (None, None)
        return Deformed(vertices, mesh)

    def _place_hand(self, centre: FloatArray, direction: FloatArray) -> TriangleMesh:
        axis, first, second = limb_frame(direction)
        frame = np.column_stack([first, second, axis])
        hand = TriangleMesh(self._hand.vertices + centre, self._hand.faces)
        forearm = TriangleMesh(self._forearm.vertices @ frame.T + centre + axis * 25.0, self._forearm.faces)
        mesh, _ = concatenate_meshes([hand, forearm])
        return mesh

    def view_poses(self, count: int) -> list[FloatArray]:
        eyes = [np.array([0.0, -600.0, 130.0]), np.array([520.0, 300.0, 130.0])]
        return [look_at(eye, np.zeros(3)) for eye in eyes[:count]]


@dataclass(frozen=True)
class _Limb:
    name: str
    joint: FloatArray
    axis: FloatArray
    length: float
    radius: float
    max_angle: float  # radians, per joint axis
    max_bend: float  # radians over the limb's length


class Toy(SoftBody):
    """A Baymax-like toy, 400 mm tall: torso, two arms, two legs, one camera inside each part."""

    TORSO_CENTRE = np.array([0.0, 0.0, 45.0])
    TORSO_AXES = (105.0, 85.0, 155.0)

    def _build(self) -> None:
        self.name, self.size_mm, self.deformation, self.dof = "toy", 400.0, "free", 13
        self.moves_in_world = True
        self.outer_color = (238, 238, 236)
        self.limbs = [
            _Limb("arm_left", np.array([-92.0, 0.0, 105.0]), np.array([-0.85, 0.0, -0.52]), 115.0, 32.0, 0.6, 0.35),
            _Limb("arm_right", np.array([92.0, 0.0, 105.0]), np.array([0.85, 0.0, -0.52]), 115.0, 32.0, 0.6, 0.35),
            _Limb("leg_left", np.array([-50.0, 0.0, -75.0]), np.array([0.0, 0.0, -1.0]), 85.0, 40.0, 0.4, 0.2),
            _Limb("leg_right", np.array([50.0, 0.0, -75.0]), np.array([0.0, 0.0, -1.0]), 85.0, 40.0, 0.4, 0.2),
        ]
        torso = ellipsoid(self.TORSO_AXES, rings=36, segments=48)
        parts = [TriangleMesh(torso.vertices + self.TORSO_CENTRE, torso.faces)]
        for limb in self.limbs:
            axis, first, second = limb_frame(limb.axis)
            tube = capsule(limb.length, limb.radius, rings=30, segments=24)
            parts.append(
                TriangleMesh(tube.vertices @ np.column_stack([first, second, axis]).T + limb.joint, tube.faces)
            )
        self.rest, self.part_of_vertex = concatenate_meshes(parts)
        torso_camera = look_at(self.TORSO_CENTRE, self.TORSO_CENTRE + np.array([0.0, 1.0, 0.2]))
        self.cameras = [CameraMount("body", torso_camera, 110.0)]
        for limb in self.limbs:
            eye = limb.joint + 28.0 * limb.axis / np.linalg.norm(limb.axis)
            self.cameras.append(CameraMount(limb.name, look_at(eye, eye + limb.axis), 100.0))
        tag_size = 55.0
        self.tags = TagSpec("tag36h11", tag_size, {})
        front = -self.TORSO_AXES[1] - 1.0
        for tag_id, (x, z) in enumerate(((-36.0, 82.0), (36.0, 82.0), (-36.0, 10.0), (36.0, 10.0))):
            # OpenCV marker axes: x right, y up, z out of the tag; out of the belly is body -y
            rotation = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
            self.tags.poses[tag_id] = rigid(rotation, np.array([x, front, z]))

    def _patches(self) -> int:
        return 160

    def deform(self, state: FloatArray, operator: Operator) -> Deformed:
        vertices = self.rest.vertices.copy()
        breathe = 1.0 + 0.03 * operator.amplitude * state[0]
        torso = self.part_of_vertex == 0
        vertices[torso] = (vertices[torso] - self.TORSO_CENTRE) * np.array([breathe, breathe, 1.0]) + self.TORSO_CENTRE
        for index, limb in enumerate(self.limbs):
            first_angle, second_angle, bend = state[1 + 3 * index : 4 + 3 * index] * operator.amplitude
            selected = self.part_of_vertex == index + 1
            axis, first, second = limb_frame(limb.axis)
            points = vertices[selected]
            along = np.clip((points - limb.joint) @ axis, 0.0, None)
            points = rotate_about(points, first, bend * limb.max_bend * along / limb.length, limb.joint)
            rotation = axis_angle(first, first_angle * limb.max_angle) @ axis_angle(
                second, second_angle * limb.max_angle
            )
            vertices[selected] = (points - limb.joint) @ rotation.T + limb.joint
        return Deformed(vertices)

    def world_pose(self, motion: FloatArray) -> FloatArray:
        translation = np.array([70.0 * motion[0], 50.0 * motion[1], 30.0 * motion[2]])
        rotation = (
            axis_angle(np.array([0.0, 0.0, 1.0]), 0.45 * motion[3])
            @ axis_angle(np.array([1.0, 0.0, 0.0]), 0.08 * motion[4])
            @ axis_angle(np.array([0.0, 1.0, 0.0]), 0.08 * motion[5])
        )
        return rigid(rotation, translation)

    def view_poses(self, count: int) -> list[FloatArray]:
        eyes = [np.array([0.0, -800.0, 100.0]), np.array([600.0, -550.0, 120.0])]
        return [look_at(eye, np.array([0.0, 0.0, 20.0])) for eye in eyes[:count]]


class Finger(SoftBody):
    """A PneuNet-like finger, 100 mm long, bending toward +z with pressure; camera at its base."""

    LENGTH, WIDTH, HEIGHT = 100.0, 20.0, 16.0
    MAX_BEND = np.radians(160.0)

    def _build(self) -> None:
        self.name, self.size_mm, self.deformation, self.dof = "finger", self.LENGTH, "free", 1
        self.outer_color = (215, 215, 225)
        tube = rounded_box_tube(self.LENGTH, self.WIDTH, self.HEIGHT, rings=70, segments=40)
        # the tube runs along its z; the finger runs along body +x, bending toward body +z
        self.rest = TriangleMesh(tube.vertices[:, [2, 0, 1]], tube.faces)
        self.part_of_vertex = np.zeros(len(self.rest.vertices), dtype=np.int32)
        self.cameras = [CameraMount("cam0", look_at(np.array([3.0, 0.0, 0.0]), np.array([50.0, 0.0, 0.0])), 100.0)]

    def deform(self, state: FloatArray, operator: Operator) -> Deformed:
        pressure = operator.amplitude * (state[0] + 1.0) / 2.0
        along, side, offset = (self.rest.vertices[:, k] for k in range(3))
        ridges = 1.0 + 0.25 * pressure * np.clip(np.sin(2.0 * np.pi * along / 12.5), 0.0, None) * (offset < 0)
        offset = offset * ridges  # the chambers on the extensible side balloon out
        curvature = max(pressure * self.MAX_BEND / self.LENGTH, 1e-9)
        radius = 1.0 / curvature
        angle = np.clip(along, 0.0, self.LENGTH) * curvature
        overshoot = along - np.clip(along, 0.0, self.LENGTH)  # caps continue straight past the ends
        x = (radius - offset) * np.sin(angle) + overshoot * np.cos(angle)
        z = radius - (radius - offset) * np.cos(angle) + overshoot * np.sin(angle)
        return Deformed(np.column_stack([x, side, z]))

    def view_poses(self, count: int) -> list[FloatArray]:
        eyes = [np.array([45.0, -300.0, 30.0]), np.array([45.0, 300.0, 30.0])]
        return [look_at(eye, np.array([45.0, 0.0, 30.0])) for eye in eyes[:count]]


BODIES: dict[str, type[SoftBody]] = {"balloon": Balloon, "toy": Toy, "finger": Finger}


def make_body(name: str, seed: int) -> SoftBody:
    return BODIES[name](seed)
