"""The synthetic rig: a soft body, its internal cameras, 1 or 2 Kinect-like views, sessions and clocks.

Two products:
- ``frames(session)``: exactly synchronised frames (every sensor sampled at the same instant),
  written straight to a softprop dataset by ``write_dataset``;
- ``recording(session)``: what a real rig would have recorded, one time-ordered stream of
  messages per sensor, each with its own clock (rate, jitter, constant offset, dropped frames),
  for the exporters and, through them, the converters.

Everything is a deterministic function of the configuration (seed included).
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime, timezone
from typing import Any, NamedTuple, TypedDict

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import (
    Body,
    BodyPose,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    Registration,
    SessionInfo,
    SourceInfo,
    ViewCloud,
)
from softprop_data.records.messages import (
    CameraInfo,
    CameraInfoMessage,
    CaptureHeader,
    DepthMessage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamSpec,
)
from softprop_data.simulate.bodies import SoftBody, make_body
from softprop_data.simulate.bodies_v2 import make_body_v2
from softprop_data.simulate.config import (
    DEFAULT_IMAGE_SIZE,
    MIN_DEPTH_SIZE,
    MIN_IMAGE_SIZE,
    POSE_DECIMALS,
    ClockModel,
    SimulationConfig,
    SimulationError,
)
from softprop_data.simulate.geometry import intrinsics_from_fov
from softprop_data.simulate.meshes import TriangleMesh, surface_samples
from softprop_data.simulate.motion import Operator, SmoothSignal, frame_counts, make_operators
from softprop_data.simulate.programmes import Programme, Role, draw_programme
from softprop_data.simulate.recording import RigDescription, SessionRecording, TagLayout
from softprop_data.simulate.render import (
    ExternalRender,
    FrameScene,
    KinectModel,
    render_external,
    render_internal,
)

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "MIN_DEPTH_SIZE",
    "MIN_IMAGE_SIZE",
    "ClockModel",
    "ClockTimes",
    "Simulation",
    "SimulationConfig",
    "SimulationError",
]

_SESSION_EPOCH = datetime(2026, 3, 2, 9, 0, tzinfo=timezone.utc)


class ClockTimes(TypedDict):
    """One sensor's stamps in a session and the true capture time of each, in ns."""

    stamp_ns: list[int]
    true_ns: list[int]


class _Scene(NamedTuple):
    """One instant: what the rays can hit, and (v2) where each internal camera is (None: its fixed pose)."""

    frame: FrameScene
    cameras: tuple[npt.NDArray[np.floating[Any]], ...] | None


class Simulation:
    """A configured synthetic rig. Create once; ask for frames or recordings per session."""

    def __init__(self, config: SimulationConfig) -> None:
        config.check()
        self.config = config
        v2 = config.generation == 2
        self.body: SoftBody = (make_body_v2 if v2 else make_body)(config.body, config.seed)
        self.operators: list[Operator] = make_operators(np.random.default_rng([config.seed, 1]), config.sessions)
        self.frame_counts = list(config.session_frames) or frame_counts(config.frames, config.sessions)
        self.programmes: list[Programme] | None = None
        self._kinect = KinectModel() if v2 else None  # v2: the more real Kinect, CPU-independent hits
        if v2:
            self.programmes = self._draw_programmes()
        width, height = config.image_size
        self.cameras = tuple(
            InternalCamera(
                name=mount.name,
                intrinsics=intrinsics_from_fov(width, height, config.fov_deg or mount.fov_deg),
                resolution=(width, height),
                pose=mount.pose,
                distortion=np.zeros(5),
            )
            for mount in self.body.cameras
        )
        depth_width, depth_height = config.depth_size
        self.views = tuple(
            ExternalView(
                name=f"kinect{index}",
                intrinsics=intrinsics_from_fov(depth_width, depth_height, config.depth_fov_deg),
                resolution=(depth_width, depth_height),
                extrinsics=pose,
                depth_scale_mm=1.0,
                registration=Registration("simulator", fitness=1.0, rmse_mm=0.0),
            )
            for index, pose in enumerate(self.body.view_poses(config.views))
        )
        self._camera_index = {camera.name: index for index, camera in enumerate(self.cameras)}
        self.prototype = surface_samples(
            self.body.rest, config.prototype_points, np.random.default_rng([config.seed, 2])
        )
        self.normalization = Normalization.enclosing(self.body.rest.vertices, margin=1.25)
        self._background = self.body.background()

    def _draw_programmes(self) -> list[Programme]:
        """Each session's programme; an interp session repeats a training session's structure (its template:
        training sessions drawn without replacement from the seed, cycling when interp sessions outnumber them)."""
        config = self.config
        train: Role = "train"
        roles = config.roles or (train,) * config.sessions
        duration = [count / config.rate_hz for count in self.frame_counts]

        def drawn(index: int, template: Programme | None = None) -> Programme:
            draw = config.interp_draw if template is not None else 0
            rules = config.programme_rules
            return draw_programme(
                config.body, config.seed, index, roles[index], duration[index], template, rules=rules, draw=draw
            )

        programmes = {index: drawn(index) for index, role in enumerate(roles) if role != "interp"}
        training = [index for index, role in enumerate(roles) if role == "train"]
        redraw = [config.interp_draw] if config.interp_draw else []  # the first draw keeps its published stream
        order = np.random.default_rng([config.seed, 10, *redraw]).permutation(training).tolist()
        interp = [index for index, role in enumerate(roles) if role == "interp"]
        for position, index in enumerate(interp):
            template = order[position % len(order)]
            programmes[index] = drawn(index, programmes[template])
            programmes[index].repeats = self.session_ids[template]
        return [programmes[index] for index in range(config.sessions)]

    # -- description ----------------------------------------------------------------------

    @property
    def session_ids(self) -> list[str]:
        return [f"s{index + 1:02d}" for index in range(self.config.sessions)]

    def session_info(self, index: int) -> SessionInfo:
        operator = self.operators[index]
        start = self.session_start_ns(index)
        return SessionInfo(
            id=self.session_ids[index],
            deformation=self.body.deformation,
            operator=operator.name,
            date=datetime.fromtimestamp(start / 1e9, tz=timezone.utc).date().isoformat(),
            notes=f"simulated {self.body.name}, seed {self.config.seed}",
            metadata={"simulator": self._session_metadata(index)},
        )

    def _session_metadata(self, index: int) -> dict[str, Any]:
        metadata = {"body": self.body.name, "seed": self.config.seed, **self.operators[index].to_metadata()}
        if self.programmes is None:
            return metadata
        del metadata["speed"], metadata["amplitude"], metadata["hands"]  # v1's sinusoid statistics
        return {**metadata, "programme": self.programmes[index].to_metadata()}

    def session_start_ns(self, index: int) -> int:
        minutes = int(np.random.default_rng([self.config.seed, 3, index]).integers(0, 8 * 60))
        return int(_SESSION_EPOCH.timestamp() * 1e9) + index * 86_400_000_000_000 + minutes * 60_000_000_000

    def dataset_body(self) -> Body:
        return Body(
            self.body.name,
            self.body.size_mm,
            self.prototype,
            rest_shape=self.body.rest.vertices.astype(np.float32),
            rest_faces=self.body.rest.faces,
        )

    def source(self) -> SourceInfo:
        return SourceInfo("simulator", self.config.sha256(), name=f"sim-{self.body.name}-seed{self.config.seed}")

    def rig(self) -> RigDescription:
        tags = None
        if self.body.tags is not None:
            tags = TagLayout(self.body.tags.family, self.body.tags.size_mm, dict(self.body.tags.poses))
        return RigDescription(
            body_name=self.body.name,
            body_size_mm=self.body.size_mm,
            prototype=self.prototype,
            normalization=self.normalization,
            cameras=self.cameras,
            views=self.views,
            pose_source="tag" if self.body.moves_in_world else "static",
            static_body_pose=None if self.body.moves_in_world else np.eye(4),
            tags=tags,
            rest_shape=self.body.rest.vertices.astype(np.float32),
            rest_faces=self.body.rest.faces,
            extra={
                "simulator": self.config.sha256(),
                "max_points": self.config.max_points,
                "clock_offsets_ms": self.clock_offsets_ms(),
            },
        )

    # -- the motion -----------------------------------------------------------------------

    def _signals(self, index: int) -> tuple[SmoothSignal, SmoothSignal]:
        operator = self.operators[index]
        rng = np.random.default_rng([self.config.seed, 4, index])
        return SmoothSignal(rng, self.body.dof, operator.speed), SmoothSignal(rng, 6, 0.5 * operator.speed)

    def state(
        self, index: int, time_s: float, signals: tuple[SmoothSignal, SmoothSignal] | None = None
    ) -> tuple[npt.NDArray[np.floating[Any]], npt.NDArray[np.floating[Any]]]:
        """Deformation state u in [-1, 1]^dof and the world pose T_world_body at ``time_s``."""
        deformation, world = signals or self._signals(index)
        return deformation(time_s), self.body.world_pose(world(time_s))

    # -- exact frames ---------------------------------------------------------------------

    def _scene(self, index: int, time_s: float, signals: tuple[SmoothSignal, SmoothSignal]) -> _Scene:
        if self.programmes is not None:
            return self._scene_v2(self.programmes[index], time_s)
        state, world_body = self.state(index, time_s, signals)
        deformed = self.body.deform(state, self.operators[index])
        body = TriangleMesh(deformed.vertices, self.body.rest.faces)
        return _Scene(FrameScene(body, deformed.occluders, self._background, self.body.tags, world_body), None)

    def _scene_v2(self, programme: Programme, time_s: float) -> _Scene:
        state = programme.at(time_s)
        deformed = self.body.pose(state, programme.params)  # type: ignore[attr-defined]
        world_body = self.body.world_pose(state["held"]) if "held" in state else np.eye(4)
        if self.config.portable_poses:
            world_body = np.round(world_body, POSE_DECIMALS)
        body = TriangleMesh(deformed.vertices, self.body.rest.faces)
        scene = FrameScene(body, deformed.occluders, self._background, self.body.tags, world_body)
        return _Scene(scene, None if self.config.fixed_cameras else deformed.cameras)

    def _render_view(
        self,
        scene: _Scene,
        view: ExternalView,
        rng: np.random.Generator,
        with_classes: bool,
        cloud_only: bool = False,
    ) -> ExternalRender:
        """One capture; ``cloud_only`` (v2 frames, whose depth image is not kept) tests the projector's shadow only
        where the cloud, its curation and the pixel classes read the depth (:func:`render_external`)."""
        v2 = {"kinect": self._kinect, "cloud_only": cloud_only} if self._kinect is not None else {}
        return render_external(
            scene.frame,
            self.body.outer_color,
            view.intrinsics,
            view.resolution,
            view.extrinsics,
            rng,
            self.config.noise,
            self.config.max_points,
            with_classes,
            **v2,  # type: ignore[arg-type]
        )

    def _render_internal(
        self, scene: _Scene, cameras: tuple[InternalCamera, ...], rng: np.random.Generator
    ) -> list[npt.NDArray[np.uint8]]:
        """Each camera from its pose this frame (v2: carried by its part) or its fixed pose (v1)."""
        specs = [
            (
                camera.intrinsics,
                camera.resolution,
                camera.pose if scene.cameras is None else scene.cameras[self._camera_index[camera.name]],
            )
            for camera in cameras
        ]
        light = self.body.size_mm
        if self._kinect is None:  # v1: exactly the call it always was
            return render_internal(scene.frame, self.body.inner_colors, specs, rng, light_range_mm=light)
        return render_internal(scene.frame, self.body.inner_colors, specs, rng, light_range_mm=light, exact=True)

    def frames(self, index: int, truth: bool = False) -> Iterator[Frame]:
        """Session ``index`` as exactly synchronised frames.

        With ``truth``, each frame also carries the noiseless deformed body (``Frame.truth``: the
        vertices of the rest mesh, float32, body frame, mm) and its view's ``pixel_class`` from the
        ray cast instead of the ``visibility`` mask (which it supersedes). The random streams are
        the same either way: every other array is identical with or without ``truth``.
        """
        signals = self._signals(index)
        rng = np.random.default_rng([self.config.seed, 5, index])
        start = self.session_start_ns(index)
        for frame in range(self.frame_counts[index]):
            time_s = frame / self.config.rate_hz
            scene = self._scene(index, time_s, signals)
            rendered = self._render_internal(scene, self.cameras, rng)
            images = {camera.name: image for camera, image in zip(self.cameras, rendered, strict=True)}
            view = self.views[frame % len(self.views)]
            capture = self._render_view(scene, view, rng, truth, cloud_only=True)
            if truth:
                cloud = ViewCloud(capture.points_body, colors=capture.point_colors, pixel_class=capture.pixel_class)
            else:
                cloud = ViewCloud(capture.points_body, colors=capture.point_colors, visibility=capture.visibility)
            pose = BodyPose(scene.frame.world_body, "simulator") if self.body.moves_in_world else None
            yield Frame(
                time_ns=start + round(time_s * 1e9),
                images=images,
                clouds={view.name: cloud},
                pose=pose,
                truth=np.asarray(scene.frame.body.vertices, dtype=np.float32) if truth else None,
            )

    # -- recordings -----------------------------------------------------------------------

    def clock_offsets_ms(self) -> dict[str, float]:
        """Per stream, what to add to its stamps to bring them onto the true clock (a measured rig calibration)."""
        offsets = {f"{camera.name}/image": -self.config.internal_clock.offset_ns / 1e6 for camera in self.cameras}
        for view in self.views:
            for kind in ("depth", "color"):
                offsets[f"{view.name}/{kind}"] = -self.config.kinect_clock.offset_ns / 1e6
        return offsets

    def streams(self) -> tuple[StreamSpec, ...]:
        specs = []
        for camera in self.cameras:
            specs.append(
                StreamSpec(f"{camera.name}/image", "image", camera.name, self.config.rate_hz, f"internal:{camera.name}")
            )
            specs.append(
                StreamSpec(f"{camera.name}/camera_info", "camera_info", camera.name, 0.0, f"internal:{camera.name}")
            )
        rate = self.config.kinect_rate_hz / len(self.views)
        for view in self.views:
            specs.append(StreamSpec(f"{view.name}/depth", "depth", view.name, rate, f"external:{view.name}"))
            specs.append(StreamSpec(f"{view.name}/color", "color", view.name, rate, f"external:{view.name}"))
            specs.append(StreamSpec(f"{view.name}/camera_info", "camera_info", view.name, 0.0, f"external:{view.name}"))
            specs.append(StreamSpec(f"tf/{view.name}", "pose", view.name, 0.0, f"extrinsics:{view.name}"))
        return tuple(specs)

    def _schedule(self, index: int) -> list[tuple[int, int, str, int, float]]:
        """Every capture of the session: (stamp_ns, order, kind, sensor index, true time s), by stamp."""
        config = self.config
        rng = np.random.default_rng([config.seed, 6, index])
        start = self.session_start_ns(index)
        duration = self.frame_counts[index] / config.rate_hz
        events: list[tuple[int, int, str, int, float]] = []
        for trigger in range(self.frame_counts[index]):
            true_s = trigger / config.rate_hz
            for camera_index in range(len(self.cameras)):
                if rng.random() < config.internal_clock.drop_rate:
                    continue
                stamp = config.internal_clock.stamp(start, true_s, rng)
                events.append((stamp, len(events), "internal", camera_index, true_s))
        phase = 0.37 / config.kinect_rate_hz  # the Kinects are not triggered with the cameras
        capture = 0
        while (true_s := phase + capture / config.kinect_rate_hz) < duration:
            view_index = capture % len(self.views)
            capture += 1
            if rng.random() < config.kinect_clock.drop_rate:
                continue
            stamp = config.kinect_clock.stamp(start, true_s, rng)
            events.append((stamp, len(events), "external", view_index, true_s))
        events.sort()
        return events

    def recording(self, index: int) -> SessionRecording:
        """Session ``index`` as a rig records it: one message stream per sensor, each on its own clock."""
        header = CaptureHeader(self.session_ids[index], self.streams(), dict(self.session_info(index).metadata))
        return SessionRecording(self.session_info(index), header, lambda: self._messages(index))

    def _calibration_messages(self, start: int) -> Iterator[Message]:
        for camera in self.cameras:
            width, height = camera.resolution
            info = CameraInfo(width, height, camera.intrinsics, camera.distortion)
            yield CameraInfoMessage(f"{camera.name}/camera_info", start, camera.name, info)
        for view in self.views:
            width, height = view.resolution
            yield CameraInfoMessage(
                f"{view.name}/camera_info", start, view.name, CameraInfo(width, height, view.intrinsics)
            )
            yield PoseMessage(f"tf/{view.name}", start, "world", view.name, view.extrinsics)

    def _messages(self, index: int) -> Iterator[Message]:
        signals = self._signals(index)
        rng = np.random.default_rng([self.config.seed, 7, index])
        schedule = self._schedule(index)
        first = min(self.session_start_ns(index), schedule[0][0]) - 1_000_000
        yield from self._calibration_messages(first)
        scenes: dict[float, _Scene] = {}
        for stamp, _, kind, sensor, true_s in schedule:
            if true_s not in scenes:
                if len(scenes) > 4:
                    scenes.pop(next(iter(scenes)))
                scenes[true_s] = self._scene(index, true_s, signals)
            scene = scenes[true_s]
            if kind == "internal":
                camera = self.cameras[sensor]
                image = self._render_internal(scene, (camera,), rng)[0]
                yield ImageMessage(f"{camera.name}/image", stamp, camera.name, image)
                continue
            view = self.views[sensor]
            capture = self._render_view(scene, view, rng, False, cloud_only=False)
            yield DepthMessage(f"{view.name}/depth", stamp, view.name, capture.depth, view.depth_scale_mm)
            yield ImageMessage(f"{view.name}/color", stamp, view.name, capture.color)

    def clock_truth(self, index: int) -> dict[str, ClockTimes]:
        """Per sensor: the stamps and the true capture times of session ``index`` (for converter tests)."""
        truth: dict[str, ClockTimes] = {}
        start = self.session_start_ns(index)
        for stamp, _, kind, sensor, true_s in self._schedule(index):
            name = self.cameras[sensor].name if kind == "internal" else self.views[sensor].name
            entry = truth.setdefault(name, ClockTimes(stamp_ns=[], true_ns=[]))
            entry["stamp_ns"].append(stamp)
            entry["true_ns"].append(start + round(true_s * 1e9))
        return truth
