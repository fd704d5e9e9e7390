"""What to simulate: ``SimulationConfig`` (with its sensor clocks and noise), checked and hashed."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from softprop_data.errors import SoftPropError
from softprop_data.limits import CAPS, cap_problem
from softprop_data.simulate.bodies import BODIES
from softprop_data.simulate.programmes import PROGRAMME_RULES, ROLES, ProgrammeRules, Role
from softprop_data.simulate.render import KinectNoise

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "MIN_DEPTH_SIZE",
    "MIN_IMAGE_SIZE",
    "POSE_DECIMALS",
    "ClockModel",
    "SimulationConfig",
    "SimulationError",
]

DEFAULT_IMAGE_SIZE = 64
"""Internal images are 64x64 by default: fast on a CPU, and the paper found 16x16 enough."""
MIN_IMAGE_SIZE = int(CAPS["internal_image_side"].low)
MIN_DEPTH_SIZE = int(CAPS["depth_side"].low)
POSE_DECIMALS = 9
"""``portable_poses``: T_world_body is rounded to 1e-9 (mm, and unitless rotation entries) before anything uses
it. The held toy's pose comes from sines, cosines and matrix products, whose last bits differ between CPUs
(1e-14 under SandyBridge emulation against AVX-512); rounded, the stored pose is the same on every CPU but in
rare ties."""


class SimulationError(SoftPropError):
    """The simulator was asked for something it cannot make."""


@dataclass(frozen=True)
class ClockModel:
    """A sensor clock: stamp = true capture time + offset + jitter; some frames never arrive."""

    offset_ns: int = 0
    jitter_ns: float = 0.0
    drop_rate: float = 0.0

    def stamp(self, start_ns: int, true_s: float, rng: np.random.Generator) -> int:
        """The stamp of a capture at ``true_s`` seconds into a session that started at ``start_ns``."""
        return start_ns + round(true_s * 1e9) + self.offset_ns + round(rng.normal(0, self.jitter_ns))


@dataclass(frozen=True)
class SimulationConfig:
    """What to simulate. ``frames`` is the total over all sessions."""

    body: Literal["balloon", "toy", "finger"]
    frames: int = 400
    sessions: int = 4
    seed: int = 0
    image_size: tuple[int, int] = (DEFAULT_IMAGE_SIZE, DEFAULT_IMAGE_SIZE)
    fov_deg: float | None = None  # internal cameras; None = the body's own choice
    views: int = 1
    depth_size: tuple[int, int] = (320, 240)
    depth_fov_deg: float = 58.0
    max_points: int = 4096
    rate_hz: float = 30.0
    kinect_rate_hz: float = 30.0
    prototype_points: int = 2048
    internal_clock: ClockModel = field(default_factory=lambda: ClockModel(0, 300_000.0, 0.01))
    kinect_clock: ClockModel = field(default_factory=lambda: ClockModel(12_500_000, 1_000_000.0, 0.01))
    noise: KinectNoise = field(default_factory=KinectNoise)
    generation: Literal[1, 2] = 1  # 2: the v2 bodies and motion programmes (softprop_data.simulate.programmes)
    roles: tuple[Role, ...] = ()  # generation 2: each session's role (train, val, test); empty: all train
    fixed_cameras: bool = False  # generation 2: internal cameras stay at their rest pose (an ablation)
    session_frames: tuple[int, ...] = ()  # generation 2: frames of each session (summing to frames); empty: equal
    portable_poses: bool = False  # generation 2 (v3): T_world_body rounded to POSE_DECIMALS, the same on every CPU
    programme_rules: ProgrammeRules = 2  # generation 2: 3 is finger-v3's family (programmes.draw_programme)
    interp_draw: int = 0  # generation 2: > 0 draws the interp sessions (templates, programmes) from other seeds

    def check(self) -> None:
        """Raise ``SimulationError`` naming the bad option."""
        if self.body not in BODIES:
            raise SimulationError(f"unknown body {self.body!r}; choose one of {sorted(BODIES)}")
        if self.frames < 1 or self.sessions < 1:
            raise SimulationError("frames and sessions must each be at least 1")
        if self.frames < self.sessions:
            raise SimulationError(
                f"{self.frames} frames cannot fill {self.sessions} sessions; give at least one frame per session"
            )
        if min(self.image_size) < MIN_IMAGE_SIZE:
            raise SimulationError(
                f"internal image size {self.image_size} is too small to render; "
                f"use at least {MIN_IMAGE_SIZE}x{MIN_IMAGE_SIZE}"
            )
        if min(self.depth_size) < MIN_DEPTH_SIZE:
            raise SimulationError(
                f"depth size {self.depth_size} is too small to render; use at least {MIN_DEPTH_SIZE}x{MIN_DEPTH_SIZE}"
            )
        self._check_caps()
        if self.views not in (1, 2):
            raise SimulationError(f"views must be 1 or 2, not {self.views}")
        if self.generation not in (1, 2):
            raise SimulationError(f"generation must be 1 or 2, not {self.generation}")
        v2_options = (
            self.roles or self.fixed_cameras or self.portable_poses or self.programme_rules != 2 or self.interp_draw
        )
        if self.generation == 1 and v2_options:
            raise SimulationError(
                "roles, fixed_cameras, portable_poses, programme_rules and interp_draw are generation-2 options; "
                "set generation=2 (a v2 preset)"
            )
        if self.programme_rules not in PROGRAMME_RULES:
            raise SimulationError(f"programme_rules must be 2 or 3, not {self.programme_rules}")
        if self.interp_draw < 0:
            raise SimulationError(f"interp_draw must be 0 (the first draw) or more, not {self.interp_draw}")
        if self.roles and (len(self.roles) != self.sessions or not set(self.roles) <= set(ROLES)):
            raise SimulationError(
                f"roles {self.roles} must give one of {', '.join(ROLES)} for each of the {self.sessions} sessions"
            )
        if "interp" in self.roles and "train" not in self.roles:
            raise SimulationError("an interp session repeats a training session; give at least one train role")
        self._check_session_frames()

    def _check_caps(self) -> None:
        """The counts and sizes that size the work and the output, held to ``softprop_data.limits.CAPS``."""
        sides = [("image_size", "internal_image_side", side) for side in self.image_size]
        sides += [("depth_size", "depth_side", side) for side in self.depth_size]
        for option, cap, value in [("frames", "frames", self.frames), ("sessions", "sessions", self.sessions), *sides]:
            problem = cap_problem(value, cap)
            if problem is not None:
                raise SimulationError(f"{option} {value} {problem} (docs/reliability.md lists every cap)")

    def _check_session_frames(self) -> None:
        if not self.session_frames:
            return
        if self.generation == 1:
            raise SimulationError("session_frames is a generation-2 option; set generation=2 (a v2 or v3 preset)")
        if len(self.session_frames) != self.sessions or min(self.session_frames) < 1:
            raise SimulationError(
                f"session_frames {self.session_frames} must give at least one frame for each of the "
                f"{self.sessions} sessions"
            )
        if sum(self.session_frames) != self.frames:
            raise SimulationError(f"session_frames {self.session_frames} must sum to frames ({self.frames})")

    def to_dict(self) -> dict[str, Any]:
        """Every option; the generation-2 ones only when set, so a v1 configuration hashes as it always did."""
        values = dataclasses.asdict(self)
        for name in _GENERATION_2_FIELDS:
            if values[name] == _DEFAULTS[name]:
                del values[name]
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SimulationConfig:
        """The configuration :meth:`to_dict` gave (after a JSON round trip: lists back to tuples)."""
        nested = {"internal_clock": ClockModel, "kinect_clock": ClockModel, "noise": KinectNoise}
        fields = {item.name for item in dataclasses.fields(cls)}
        unknown = set(values) - fields
        if unknown:
            raise SimulationError(f"unknown simulation options {sorted(unknown)}; known: {sorted(fields)}")
        given: dict[str, Any] = {}
        for name, value in values.items():
            if name in nested:
                given[name] = nested[name](**value)
            else:
                given[name] = tuple(value) if isinstance(value, list) else value
        return cls(**given)

    def sha256(self) -> str:
        """The simulator's source hash: a sha256 of the canonical configuration."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode("utf-8")).hexdigest()


_GENERATION_2_FIELDS = (
    "generation",
    "roles",
    "fixed_cameras",
    "session_frames",
    "portable_poses",
    "programme_rules",
    "interp_draw",
)
_DEFAULTS = {
    item.name: item.default for item in dataclasses.fields(SimulationConfig) if item.name in _GENERATION_2_FIELDS
}
