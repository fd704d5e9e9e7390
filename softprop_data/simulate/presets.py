"""The benchmark's canonical simulated datasets: fixed bodies, seeds, sizes and official splits.

Sizes follow the DeepSoRo paper's captures: 7,000 toy frames (5,775 + 1,225) and 3,200
balloon frames (2,666 + 534), each over four sessions with a different operator; the finger
is sized like the balloon. The official split is by session: the last session is the test
part, so no test frame has a neighbouring frame of the same session in training.

``scale`` makes a smaller version of the same preset (same body, seed, sessions and sizes,
fewer frames per session), which is what the demo and the tests run. ``requested_config`` holds
the rules of ``softprop-data simulate``: what a preset fixes and what may override it.
``softprop_data.splits.official_split`` writes a preset's official split.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, Literal, TypedDict

from softprop_data.simulate.programmes import Role
from softprop_data.simulate.simulator import DEFAULT_IMAGE_SIZE, SimulationConfig, SimulationError

__all__ = [
    "BOARDS",
    "PRESETS",
    "PRESET_FIXES",
    "V2_OPTIONS",
    "Preset",
    "Rendering",
    "SimulationUsageError",
    "get_preset",
    "requested_config",
]

BodyName = Literal["balloon", "toy", "finger"]
Board = Literal["interp", "compose"]
BOARDS: tuple[Board, ...] = ("interp", "compose")
"""A v3 preset's two official boards, one per kind of test session; both share the training part."""
# v2 frames per session: each v2 preset simulates in <= 10 minutes on 2 cores (benchmarks/bench_simulate.py)
TOY_V2_FRAMES = 250
BALLOON_V2_FRAMES = 230
FINGER_V2_FRAMES = 250
# v3 frames per session: training parts at least the paper's (toy 5,775 frames, balloon 2,666), over six sessions;
# val and test sessions 250 frames each
TOY_V3_TRAIN_FRAMES = 963
BALLOON_V3_TRAIN_FRAMES = 445
FINGER_V3_TRAIN_FRAMES = 445
V3_EVAL_FRAMES = 250
PRESET_FIXES = ("body", "frames", "sessions", "seed")
V2_OPTIONS = ("fixed_cameras",)
"""Options that only a v2 preset takes."""
"""What a preset fixes; only a smaller ``scale`` of it, and rendering options, may change."""


@dataclass(frozen=True)
class Preset:
    """One canonical dataset: what to simulate and how to split it."""

    name: str
    body: BodyName
    sessions: int
    frames_per_session: int
    seed: int
    image_size: tuple[int, int]
    depth_size: tuple[int, int]
    views: int
    occluders: str
    test_sessions: tuple[str, ...]
    split_method: Literal["session"] = "session"
    paper_frames: int | None = None  # the paper's capture of the same body, for comparison
    generation: Literal[1, 2, 3] = 1  # 2: v2 bodies, motion programmes, cameras that ride their parts, truth
    val_sessions: tuple[str, ...] = ()  # v2, v3: the official split's val part
    interp_sessions: tuple[str, ...] = ()  # v3: test sessions that repeat a training session's structure
    compose_sessions: tuple[str, ...] = ()  # v3: test sessions of held-out combinations
    session_frames: tuple[int, ...] = ()  # v3: frames of each session at full size (v1, v2: frames_per_session)
    interp_draw: int = 0  # v3: > 0 where the first draw of the interp sessions leaked (SimulationConfig.interp_draw)

    @property
    def frames(self) -> int:
        return sum(self.session_frames) if self.session_frames else self.sessions * self.frames_per_session

    @property
    def boards(self) -> dict[Board, tuple[str, ...]]:
        """A v3 preset's official boards and their test sessions (none for v1 and v2: one official split)."""
        if self.generation < 3:
            return {}
        return {"interp": self.interp_sessions, "compose": self.compose_sessions}

    @property
    def roles(self) -> tuple[Role, ...]:
        """Each session's role: train, val or test (v1, v2); train, val, interp or compose (v3)."""
        return tuple(self._role(session) for session in self.session_ids)

    def _role(self, session: str) -> Role:
        for role, named in (("interp", self.interp_sessions), ("compose", self.compose_sessions)):
            if session in named:
                return role  # type: ignore[return-value]
        return "test" if session in self.test_sessions else "val" if session in self.val_sessions else "train"

    @property
    def session_ids(self) -> tuple[str, ...]:
        """The simulator names sessions s01, s02, ..."""
        return tuple(f"s{index + 1:02d}" for index in range(self.sessions))

    def frames_at(self, scale: float = 1.0) -> int:
        """Total frames of the version at ``scale`` (at least one frame per session)."""
        return sum(self.session_frames_at(scale))

    def session_frames_at(self, scale: float = 1.0) -> tuple[int, ...]:
        """Frames of each session of the version at ``scale`` (at least one each)."""
        check_scale(scale)
        full = self.session_frames or (self.frames_per_session,) * self.sessions
        return tuple(max(1, round(count * scale)) for count in full)

    def config(self, scale: float = 1.0, **overrides: Any) -> SimulationConfig:
        """The simulator configuration of this preset at ``scale``; ``overrides`` replace rendering options."""
        fixed = set(PRESET_FIXES) & set(overrides)
        if fixed:
            raise SimulationError(
                f"preset {self.name} fixes {', '.join(sorted(fixed))}; use scale for a smaller version"
            )
        config = SimulationConfig(
            self.body,
            frames=self.frames_at(scale),
            sessions=self.sessions,
            seed=self.seed,
            image_size=self.image_size,
            depth_size=self.depth_size,
            views=self.views,
        )
        if self.generation >= 2:  # v3 simulates v2's bodies, Kinect and curation
            config = dataclasses.replace(config, generation=2, roles=self.roles)
        if self.generation >= 3:  # v3 stores poses that are the same on every CPU
            config = dataclasses.replace(config, session_frames=self.session_frames_at(scale), portable_poses=True)
        if self.generation >= 3 and self.body == "finger":  # the toy and balloon draw alike under both rules
            config = dataclasses.replace(config, programme_rules=3)
        if self.interp_draw:
            config = dataclasses.replace(config, interp_draw=self.interp_draw)
        return dataclasses.replace(config, **overrides) if overrides else config

    def to_dict(self) -> dict[str, Any]:
        values = {**dataclasses.asdict(self), "frames": self.frames}
        for name in _V3_FIELDS if self.generation < 3 else ():  # v1 and v2 presets read as they always did
            del values[name]
        if self.generation == 1:
            del values["generation"], values["val_sessions"]
        if not self.interp_draw:
            del values["interp_draw"]
        return values


_V3_FIELDS = ("interp_sessions", "compose_sessions", "session_frames")


def check_scale(scale: float) -> None:
    if not 0.0 < scale <= 1.0:
        raise SimulationError(f"scale {scale} is outside (0, 1]; give e.g. 0.01 for a small version of the preset")


def _v1(
    name: str, body: BodyName, *, frames_per_session: int, seed: int, occluders: str, paper_frames: int | None = None
) -> Preset:
    """A v1 preset: four sessions, the last one the test part, default internal images, one Kinect-sized view."""
    return Preset(
        name=name,
        body=body,
        sessions=4,
        frames_per_session=frames_per_session,
        seed=seed,
        image_size=(DEFAULT_IMAGE_SIZE, DEFAULT_IMAGE_SIZE),
        depth_size=(320, 240),
        views=1,
        occluders=occluders,
        test_sessions=("s04",),
        paper_frames=paper_frames,
    )


def _v2(name: str, body: BodyName, *, frames_per_session: int, seed: int, occluders: str) -> Preset:
    """A v2 preset: a v1 preset's images and view, seven sessions (s01-s04 train, s05 val, s06-s07 test); truth
    always written."""
    v1 = _v1(name, body, frames_per_session=frames_per_session, seed=seed, occluders=occluders)
    return dataclasses.replace(v1, sessions=7, test_sessions=("s06", "s07"), generation=2, val_sessions=("s05",))


def _v3(name: str, body: BodyName, *, train_frames: int, seed: int, occluders: str, interp_draw: int = 0) -> Preset:
    """A v3 preset: v2's body, Kinect and curation over eleven sessions: s01-s06 train, s07 val, s08-s09 interp
    and s10-s11 compose (the test parts of its two boards)."""
    v2 = _v2(name, body, frames_per_session=train_frames, seed=seed, occluders=occluders)
    return dataclasses.replace(
        v2,
        sessions=11,
        test_sessions=(),
        generation=3,
        val_sessions=("s07",),
        interp_sessions=("s08", "s09"),
        compose_sessions=("s10", "s11"),
        session_frames=(train_frames,) * 6 + (V3_EVAL_FRAMES,) * 5,
        interp_draw=interp_draw,
    )


_HANDS = "1 to 3 hands with forearms per session (compliant deformation)"
_FREE = "none (free deformation)"
_CONTACTS = "1 to 3 contacts at once: palms with forearms, fingertips, a flat tool (compliant deformation)"
_PROBE = "a probe pressing on the finger (free deformation)"

PRESETS: dict[str, Preset] = {
    preset.name: preset
    for preset in (
        _v1("toy-v1", "toy", frames_per_session=1750, seed=2, occluders=_FREE, paper_frames=7000),
        _v1("balloon-v1", "balloon", frames_per_session=800, seed=1, occluders=_HANDS, paper_frames=3200),
        _v1("finger-v1", "finger", frames_per_session=800, seed=3, occluders=_FREE),
        _v2("toy-v2", "toy", frames_per_session=TOY_V2_FRAMES, seed=22, occluders=_FREE),
        _v2("balloon-v2", "balloon", frames_per_session=BALLOON_V2_FRAMES, seed=21, occluders=_CONTACTS),
        _v2("finger-v2", "finger", frames_per_session=FINGER_V2_FRAMES, seed=23, occluders=_PROBE),
        _v3("toy-v3", "toy", train_frames=TOY_V3_TRAIN_FRAMES, seed=32, occluders=_FREE),
        _v3("balloon-v3", "balloon", train_frames=BALLOON_V3_TRAIN_FRAMES, seed=31, occluders=_CONTACTS),
        # the first draws of finger-v3's interp part leaked (21% to 32% of its frames near-duplicate in image
        # space); draw 10 repeats two strongly bent training sessions and holds the goal (docs/presets.md)
        _v3("finger-v3", "finger", train_frames=FINGER_V3_TRAIN_FRAMES, seed=33, occluders=_PROBE, interp_draw=10),
    )
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise SimulationError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None


class SimulationUsageError(SimulationError):
    """Options that a preset fixes, or that need one, or that contradict each other (the CLI exits 2)."""


class Rendering(TypedDict, total=False):
    """How the rig renders, which options typed out may change in a preset."""

    views: int
    image_size: tuple[int, int]
    depth_size: tuple[int, int]
    fov_deg: float | None


def requested_config(
    preset: str | None,
    *,
    body: str | None,
    scale: float,
    frames: int,
    sessions: int,
    seed: int,
    rendering: Rendering,
    given: Collection[str],
    fixed_cameras: bool = False,
) -> SimulationConfig:
    """The configuration of what the user asked for; ``given`` names the options typed out (the rest are defaults).

    Without a preset, ``body`` with its own frames, sessions and seed. A preset fixes those four; its ``scale``
    makes a smaller version, and the rendering options typed out override the preset's. The v2 options
    (``fixed_cameras``) need a v2 preset.
    """
    v2_options = [f"--{name.replace('_', '-')}" for name in V2_OPTIONS if name in given]
    if v2_options and (preset is None or get_preset(preset).generation < 2):
        v2 = [name for name in PRESETS if PRESETS[name].generation >= 2]
        if preset is None:
            what, instead = "it needs a v2 preset", f"give --preset {' or '.join(v2)}"
        else:
            same_body = [name for name in v2 if PRESETS[name].body == get_preset(preset).body]
            what, instead = f"preset {preset} is a v1 preset", f"use --preset {same_body[0]}, or leave it out"
        raise SimulationUsageError(f"{', '.join(v2_options)} is a v2 option and {what}; {instead}")
    if preset is None:
        if body is None:
            raise SimulationUsageError("give --body balloon|toy|finger, or --preset NAME")
        if "scale" in given:
            raise SimulationUsageError("--scale needs --preset; without one, give --frames")
        if frames < sessions:
            raise SimulationUsageError(
                f"--frames {frames} cannot fill --sessions {sessions}; give at least one frame per session"
            )
        return SimulationConfig(body, frames=frames, sessions=sessions, seed=seed, **rendering)  # type: ignore[arg-type]
    fixed = [f"--{name}" for name in PRESET_FIXES if name in given]
    if fixed:
        pronoun = "it" if len(fixed) == 1 else "them"
        raise SimulationUsageError(
            f"--preset {preset} fixes {', '.join(fixed)}; leave {pronoun} out (--scale makes a smaller version)"
        )
    overrides: dict[str, Any] = {key: value for key, value in rendering.items() if key in given}
    if "fixed_cameras" in given:
        overrides["fixed_cameras"] = fixed_cameras
    return get_preset(preset).config(scale, **overrides)
