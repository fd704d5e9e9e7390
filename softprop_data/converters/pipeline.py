"""The conversion pipeline: recordings + mapping -> records -> synchronised frames -> a softprop file.

One recording becomes one session. A reader yields the recording's messages; the mapping says
which topic is which camera or view; the synchroniser pairs them into frames; depth becomes a
body-frame cloud; ``DatasetWriter`` writes, atomically, so a failure leaves the destination as
it was. The pipeline streams: memory stays bounded however long the recording is.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.capture.cleaning import ChromaKey, CleaningOptions, HsvRange, clean_view
from softprop_data.capture.depth import check_depth_size, depth_to_points
from softprop_data.capture.mapping import CaptureMapping, ProcessingMapping, SessionMapping, ViewMapping, read_mapping
from softprop_data.capture.ply import read_ply
from softprop_data.capture.registration import normalization_for
from softprop_data.capture.transforms import invert_rigid
from softprop_data.converters.base import BadMessage, OnError, ReaderOptions, SourceReader, sha256_of_paths
from softprop_data.converters.raw import RawPattern
from softprop_data.converters.sync import Synchroniser, SyncReport
from softprop_data.errors import ConversionError, RecordError
from softprop_data.format.imagecodec import decode_image
from softprop_data.format.writer import DatasetWriter, SessionWriter
from softprop_data.records.dataset import (
    NAME_PATTERN,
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
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
)

__all__ = ["ConversionResult", "ConvertOptions", "SessionPlan", "convert", "plan_conversion"]

MAPPING_FILE = "mapping.toml"
Matrix = npt.NDArray[np.floating[Any]]


@dataclass(frozen=True)
class ConvertOptions:
    """Choices a curator makes on the command line; None keeps what the mapping says."""

    on_error: OnError = "fail"
    session_id: str | None = None
    operator: str | None = None
    deformation: Literal["free", "compliant"] | None = None
    body: str | None = None
    body_size_mm: float | None = None
    tolerance_ms: float | None = None
    image_encoding: Literal["raw", "png", "jpeg"] = "raw"
    raw_pattern: RawPattern | None = None  # how to read an ad-hoc folder of image files
    normalization: Literal["data", "mapping"] = "data"  # fit the [-1, 1] cube to the clouds, or keep the mapping's
    prototype_points: int = 2048  # where the body's prototype must be made from the first cloud


@dataclass(frozen=True)
class SessionPlan:
    """One recording to convert into one session."""

    path: Path
    session: SessionMapping


@dataclass(frozen=True)
class ConversionResult:
    path: Path
    fingerprint: str
    frames: int
    reports: dict[str, SyncReport]
    bad_messages: tuple[BadMessage, ...] = ()


@dataclass
class _Calibration:
    cameras: list[InternalCamera] = field(default_factory=list)
    views: list[ExternalView] = field(default_factory=list)


def plan_conversion(
    sources: Sequence[Path], mapping_path: Path | None = None
) -> tuple[CaptureMapping, Path, list[SessionPlan]]:
    """The mapping and the sessions to convert.

    An export folder (one holding ``mapping.toml``) converts every session its mapping lists.
    Otherwise each source is one recording, described by ``mapping_path`` or by a
    ``mapping.toml`` beside it; its session comes from the mapping entry naming that recording,
    or is named after the file.
    """
    if not sources:
        raise ConversionError("no source given; name a recording or an export folder")
    for source in sources:
        if not source.exists():
            raise ConversionError(f"{source}: no such file or folder; check the path")
    if mapping_path is None and len(sources) == 1 and (sources[0] / MAPPING_FILE).is_file():
        folder = sources[0]
        mapping = read_mapping(folder / MAPPING_FILE)
        return mapping, folder, [SessionPlan(folder / session.recording, session) for session in mapping.sessions]
    beside = {source.parent / MAPPING_FILE for source in sources if (source.parent / MAPPING_FILE).is_file()}
    if mapping_path is None and not beside and len(sources) == 1 and _is_legacy(sources[0]):
        from softprop_data.converters.deepsoro import default_mapping

        mapping = default_mapping(
            sources[0], session=sources[0].name if NAME_PATTERN.fullmatch(sources[0].name) else "s01"
        )
        return mapping, sources[0], [SessionPlan(sources[0], mapping.sessions[0])]
    if mapping_path is None:
        found = {source.parent / MAPPING_FILE for source in sources if (source.parent / MAPPING_FILE).is_file()}
        if len(found) != 1:
            raise ConversionError(
                f"{sources[0]}: no mapping file; pass --mapping FILE (softprop-data convert --inspect {sources[0]} "
                "prints a starter one)"
            )
        mapping_path = found.pop()
    mapping = read_mapping(mapping_path)
    by_recording = {(mapping_path.parent / session.recording).resolve(): session for session in mapping.sessions}
    plans = []
    for source in sources:
        session = by_recording.get(source.resolve())
        if session is None:
            default = mapping.sessions[0] if mapping.sessions else None
            session = SessionMapping(
                id=_session_id(source),
                recording=source.name,
                deformation=default.deformation if default else "free",
            )
        plans.append(SessionPlan(source, session))
    return mapping, mapping_path.parent, plans


def first_camera_infos(reader: SourceReader, topics: Collection[str]) -> dict[str, CameraInfo]:
    """The first camera info on each topic, reading only as far as it takes to find them all."""
    infos: dict[str, CameraInfo] = {}
    for message in reader.messages(sorted(topics)):
        if isinstance(message, CameraInfoMessage) and message.stream not in infos:
            infos[message.stream] = message.info
            if len(infos) == len(set(topics)):
                break
    return infos


def _session_id(source: Path) -> str:
    """A session id from a recording's name: characters a session name may not hold become '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", source.stem or source.name).lstrip("_.-")[:64]
    return name if NAME_PATTERN.fullmatch(name) else "s01"


def _is_legacy(path: Path) -> bool:
    return path.is_dir() and (path / "in").is_dir() and (path / "ex").is_dir()


def _legacy_intrinsics(folder: Path, mapping: CaptureMapping) -> dict[str, CameraInfo]:
    """Legacy folders carry no calibration: nominal pinholes (90 degrees inside, Kinect v1 outside)."""
    first = next(iter(sorted((folder / "in").glob("*.npy"))), None)
    if first is None:
        raise ConversionError(f"{folder}/in: no .npy images; a legacy DeepSoRo folder holds in/0.npy, in/1.npy, ...")
    shape = np.load(first, mmap_mode="r", allow_pickle=False).shape
    height, width = (shape[1], shape[2]) if len(shape) == 3 and shape[0] == 15 else (shape[0], shape[1])
    focal = width / 2.0  # tan(45 degrees) = 1
    inside = np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    kinect = np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])
    infos = {camera.name: CameraInfo(int(width), int(height), inside) for camera in mapping.cameras}
    infos.update({view.name: CameraInfo(640, 480, kinect) for view in mapping.views})
    return infos


def open_session_reader(
    path: Path, mapping: CaptureMapping, options: ReaderOptions, convert: ConvertOptions
) -> SourceReader:
    from softprop_data.converters import open_reader

    if mapping.source.kind == "deepsoro":
        from softprop_data.converters.deepsoro import DeepSoRoReader

        return DeepSoRoReader(path, options, intrinsics=_legacy_intrinsics(path, mapping))
    if mapping.source.kind == "raw" and convert.raw_pattern is not None:
        from softprop_data.converters.raw import RawCaptureReader

        return RawCaptureReader(path, options, pattern=convert.raw_pattern)
    return open_reader(path, mapping.source.kind, options)


class _SessionConverter:
    """Converts one recording: checks its topics, reads calibration, then streams frames."""

    def __init__(
        self, plan: SessionPlan, mapping: CaptureMapping, options: ConvertOptions, bad: list[BadMessage]
    ) -> None:
        self.plan = plan
        self.mapping = mapping
        self.options = options
        self.where = str(plan.path)
        reader_options = ReaderOptions(mapping.source.length_unit, options.on_error, bad.append)
        self.bad = bad
        self.frames_without_tags = 0
        self.views_without_color = 0
        self.bounds: list[npt.NDArray[np.float32]] = []  # per cloud: its bounding box, for the normalization
        self._cleaning: dict[str, CleaningOptions] = {}
        self.reader = open_session_reader(plan.path, mapping, reader_options, options)

    # -- topics and calibration ---------------------------------------------------------------

    def required_topics(self) -> dict[str, str]:
        """topic -> what it is, for every topic the mapping asks of this recording."""
        topics = {}
        for camera in self.mapping.cameras:
            topics[camera.image] = f"camera {camera.name} images"
            topics[camera.camera_info] = f"camera {camera.name} calibration"
        for view in self.mapping.views:
            topics[view.camera_info] = f"view {view.name} calibration"
            if view.cloud is not None and not view.depth:
                topics[view.cloud] = f"view {view.name} clouds"
            else:
                topics[view.depth] = f"view {view.name} depth"
            if view.color is not None:
                topics[view.color] = f"view {view.name} colour"
        if self.mapping.body.pose.topic is not None:
            topics[self.mapping.body.pose.topic] = "body pose"
        return topics

    def check_topics(self) -> None:
        pose = self.mapping.body.pose
        if pose.source == "tag" and pose.topic is None and not any(view.color for view in self.mapping.views):
            raise ConversionError(
                f"{self.where}: the body pose comes from tags, but no view has a colour topic to find them in; "
                "give the views' color topics or a body.pose.topic"
            )
        if pose.source == "tag" and not (pose.size_mm and pose.size_mm > 0):
            raise ConversionError(f"{self.where}: tag size not given; set body.pose.size_mm in the mapping (mm)")
        available = {info.topic for info in self.reader.topics()}
        for topic, meaning in self.required_topics().items():
            if topic not in available:
                raise ConversionError(
                    f"{self.where}: topic {topic!r} ({meaning}) named in the mapping is not in the recording; "
                    f"it has {', '.join(sorted(available)) or 'no topics'}; fix the mapping"
                )

    def calibration(self) -> _Calibration:
        wanted = {camera.camera_info for camera in self.mapping.cameras} | {
            view.camera_info for view in self.mapping.views
        }
        infos = first_camera_infos(self.reader, wanted)
        for owner, topic in [(f"camera {c.name}", c.camera_info) for c in self.mapping.cameras] + [
            (f"depth view {v.name}", v.camera_info) for v in self.mapping.views
        ]:
            if topic not in infos:
                raise ConversionError(
                    f"{self.where}: intrinsics missing for {owner}: no camera info message on {topic!r}; "
                    "record the calibration or fix the mapping"
                )
        calibration = _Calibration()
        for camera in self.mapping.cameras:
            info = infos[camera.camera_info]
            calibration.cameras.append(
                InternalCamera(
                    camera.name,
                    np.asarray(info.intrinsics),
                    (info.width, info.height),
                    np.asarray(camera.T_body_camera),
                    np.asarray(info.distortion, dtype=np.float64).reshape(-1),
                    _distortion_model(info.distortion_model),
                )
            )
        for view in self.mapping.views:
            info = infos[view.camera_info]
            registration = Registration(view.registration.method, view.registration.fitness, view.registration.rmse_mm)
            calibration.views.append(
                ExternalView(
                    view.name,
                    np.asarray(info.intrinsics),
                    (info.width, info.height),
                    np.asarray(view.T_world_view),
                    view.depth_scale_mm,
                    np.asarray(info.distortion, dtype=np.float64).reshape(-1),
                    registration,
                )
            )
        return calibration

    # -- frames -------------------------------------------------------------------------------

    def _synchroniser(self) -> Synchroniser:
        cameras = [camera.image for camera in self.mapping.cameras]
        anchor = self.mapping.sync.reference if self.mapping.sync.reference in cameras else cameras[0]
        optional = []
        for view in self.mapping.views:
            optional.append(view.depth if view.depth else view.cloud or "")
            if view.color is not None:
                optional.append(view.color)
        required = list(cameras)
        if self.mapping.body.pose.topic is not None:
            required.append(self.mapping.body.pose.topic)
        tolerance = (
            self.options.tolerance_ms if self.options.tolerance_ms is not None else self.mapping.sync.tolerance_ms
        )
        return Synchroniser(anchor, required, [topic for topic in optional if topic], round(tolerance * 1e6))

    def _monotonic(self, messages: Iterator[Message]) -> Iterator[Message]:
        """Messages on the common clock (the mapping's known offsets applied), each stream strictly increasing."""
        last: dict[str, int] = {}
        offsets = {topic: round(value * 1e6) for topic, value in self.mapping.sync.offsets_ms.items()}
        for message in messages:
            offset = offsets.get(message.stream)
            if offset:
                message = dataclasses.replace(message, time_ns=message.time_ns + offset)
            previous = last.get(message.stream)
            if previous is not None and message.time_ns <= previous:
                problem = (
                    f"{self.where}: topic {message.stream!r}: timestamps do not increase ({previous} then "
                    f"{message.time_ns} ns); fix the recording's clock or pass --on-error skip"
                )
                if self.options.on_error == "fail":
                    raise ConversionError(problem)
                self.bad.append(BadMessage(self.where, message.stream, message.time_ns, "timestamp does not increase"))
                continue
            last[message.stream] = message.time_ns
            yield message

    def frames(self, calibration: _Calibration, progress: Callable[[int], None] | None) -> Iterator[Frame]:
        self.synchroniser = sync = self._synchroniser()
        for message in self._monotonic(self.reader.messages(sync.streams)):
            if progress is not None and message.stream == sync.anchor:
                progress(1)
            for synced in sync.push(message):
                frame = self._frame(synced.time_ns, synced.messages, calibration)
                if frame is not None:
                    yield frame
        for synced in sync.finish():
            frame = self._frame(synced.time_ns, synced.messages, calibration)
            if frame is not None:
                yield frame

    def _body_pose(
        self, time_ns: int, messages: dict[str, Message], calibration: _Calibration
    ) -> tuple[npt.NDArray[np.float64], BodyPose | None] | None:
        """T_world_body and what to store of it; None where tags define it and none is seen."""
        pose = self.mapping.body.pose
        if pose.topic is not None:
            tracked = messages[pose.topic]
            if not isinstance(tracked, PoseMessage):
                raise ConversionError(
                    f"{self.where}: topic {pose.topic!r} carries {type(tracked).__name__}, not a pose"
                )
            matrix = np.asarray(tracked.matrix, dtype=np.float64)
            return matrix, BodyPose(matrix, "tf")
        if pose.source == "tag":
            return self._tag_pose(time_ns, messages, calibration)
        if pose.T_world_body is None:
            raise ConversionError(f"{self.where}: the mapping gives no T_world_body and no pose topic")
        return np.asarray(pose.T_world_body, dtype=np.float64), None

    def _tag_pose(
        self, time_ns: int, messages: dict[str, Message], calibration: _Calibration
    ) -> tuple[npt.NDArray[np.float64], BodyPose | None] | None:
        from softprop_data.capture.tags import detect_tags, estimate_body_pose

        pose = self.mapping.body.pose
        layout = {tag.id: tag.T_body_tag for tag in pose.tags}
        for view, record in zip(self.mapping.views, calibration.views, strict=True):
            color = messages.get(view.color) if view.color is not None else None
            if not isinstance(color, ImageMessage):
                continue
            where = f"{self.where}: view {view.name}, frame at {time_ns} ns"
            detections = detect_tags(self._pixels(color), pose.family or "tag36h11", refine=True, where=where)
            estimate = estimate_body_pose(
                detections, layout, pose.size_mm or 0.0, np.asarray(record.intrinsics), record.distortion, where=where
            )
            if estimate is not None:
                world_body = np.asarray(record.extrinsics, dtype=np.float64) @ estimate.T_view_body
                stored = BodyPose(world_body, "tag", True, estimate.reprojection_error_px, estimate.tags_seen)
                return world_body, stored
        self.frames_without_tags += 1
        if pose.on_missing == "drop":
            return None
        return np.eye(4), BodyPose(np.eye(4), "tag", valid=False)

    def _frame(self, time_ns: int, messages: dict[str, Message], calibration: _Calibration) -> Frame | None:
        images = {}
        for camera in self.mapping.cameras:
            message = messages[camera.image]
            if not isinstance(message, ImageMessage):
                raise ConversionError(
                    f"{self.where}: topic {camera.image!r} carries {type(message).__name__}, not images"
                )
            images[camera.name] = message.image
        located = self._body_pose(time_ns, messages, calibration)
        if located is None:
            return None
        world_body, body_pose = located
        clouds: dict[str, ViewCloud] = {}
        if body_pose is not None and not body_pose.valid:
            return Frame(time_ns=time_ns, images=images, clouds=clouds, pose=body_pose)
        body_world = invert_rigid(world_body)
        for view, record in zip(self.mapping.views, calibration.views, strict=True):
            cloud = self._view_cloud(view, messages, record, body_world, time_ns)
            if cloud is not None:
                clouds[view.name] = cloud
                self.bounds.append(np.stack([cloud.points.min(axis=0), cloud.points.max(axis=0)]))
        return Frame(time_ns=time_ns, images=images, clouds=clouds, pose=body_pose)

    def _view_cloud(
        self,
        view: ViewMapping,
        messages: dict[str, Message],
        record: ExternalView,
        body_world: npt.NDArray[np.float64],
        time_ns: int,
    ) -> ViewCloud | None:
        topic = view.depth or view.cloud or ""
        message = messages.get(topic)
        if message is None:
            return None
        body_view = body_world @ np.asarray(record.extrinsics, dtype=np.float64)
        color_message = messages.get(view.color) if view.color is not None else None
        color_image = self._pixels(color_message) if isinstance(color_message, ImageMessage) else None
        scale = self._depth_scale(view, message)
        if isinstance(message, DepthMessage) and view.color is not None and color_image is None:
            self.views_without_color += 1  # colour and depth come as a pair; a lone depth image is left out
            return None
        if isinstance(message, DepthMessage) and view.processing is not None:
            cleaned = clean_view(
                np.asarray(message.depth),
                scale,
                np.asarray(record.intrinsics),
                color_image,
                self._cleaning_options(view),
                body_view,
                width=record.resolution[0],
                height=record.resolution[1],
                where=f"{self.where}: view {view.name}, frame at {time_ns} ns",
            )
            if len(cleaned.points_body) == 0:
                return None
            return ViewCloud(cleaned.points_body, colors=cleaned.colors, visibility=cleaned.visibility)
        colors = None
        if isinstance(message, DepthMessage):
            depth = np.asarray(message.depth)
            check_depth_size(depth, *record.resolution, f"{self.where}: view {view.name}, frame at {time_ns} ns")
            projection = depth_to_points(depth, scale, np.asarray(record.intrinsics))
            points = projection.points
            if color_image is not None and color_image.shape[:2] == depth.shape[:2]:
                colors = color_image[projection.rows, projection.columns]
        elif isinstance(message, CloudMessage):
            points = np.asarray(message.points, dtype=np.float64)
            colors = message.colors
        else:
            raise ConversionError(
                f"{self.where}: topic {topic!r} carries {type(message).__name__}, not depth or clouds"
            )
        if len(points) == 0:
            return None
        body_points = points @ body_view[:3, :3].T + body_view[:3, 3]
        return ViewCloud(body_points.astype(np.float32), colors=colors)

    @staticmethod
    def _depth_scale(view: ViewMapping, message: Message) -> float:
        """Integer depth is in the units the mapping's depth_scale_mm gives; float depth carries its own unit."""
        if isinstance(message, DepthMessage) and np.asarray(message.depth).dtype.kind in "iu":
            return float(view.depth_scale_mm)
        return float(message.depth_scale_mm) if isinstance(message, DepthMessage) else 1.0

    def _cleaning_options(self, view: ViewMapping) -> CleaningOptions:
        if view.name not in self._cleaning:
            self._cleaning[view.name] = cleaning_options(view.processing or ProcessingMapping(), view.color is not None)
        return self._cleaning[view.name]

    def _pixels(self, message: ImageMessage) -> npt.NDArray[np.uint8]:
        if isinstance(message.image, EncodedImage):
            pixels = decode_image(message.image.data)
            if pixels is None:
                raise ConversionError(
                    f"{self.where}: topic {message.stream!r} at {message.time_ns} ns: image does not decode"
                )
            return pixels
        return np.asarray(message.image)

    def close(self) -> None:
        self.reader.close()


def cleaning_options(processing: ProcessingMapping, has_color: bool) -> CleaningOptions:
    """The capture-geometry cleaning a mapping's ``processing`` table asks for."""

    def hsv(pair: Matrix) -> HsvRange:
        low, high = (tuple(round(float(value)) for value in row) for row in np.asarray(pair).reshape(2, 3))
        return HsvRange(low, high)  # type: ignore[arg-type]

    default = ChromaKey()
    chroma = None
    if processing.chroma_key and has_color:
        chroma = ChromaKey(
            background=(hsv(processing.background_hsv),)
            if processing.background_hsv is not None
            else default.background,
            gloves=tuple(hsv(glove) for glove in processing.glove_hsv) or default.gloves,
        )
    box = None
    if processing.box_mm is not None:
        low, high = (tuple(float(value) for value in row) for row in np.asarray(processing.box_mm).reshape(2, 3))
        box = (low, high)
    return CleaningOptions(
        chroma=chroma,
        range_mm=processing.range_mm,
        box_mm=box,  # type: ignore[arg-type]
        outlier_neighbours=processing.outlier_neighbours,
        outlier_std_ratio=processing.outlier_std_ratio,
        target_points=processing.max_points,
        downsample=processing.downsample,
        seed=processing.seed,
    )


def _distortion_model(name: str) -> str:
    known = {"plumb_bob", "rational_polynomial", "equidistant", "none"}
    return name if name in known else "plumb_bob" if name in ("", "radtan") else "none"


def _prototype(
    mapping: CaptureMapping, folder: Path, converter: _SessionConverter, calibration: _Calibration
) -> npt.NDArray[np.float32]:
    """The mapping's prototype PLY; a legacy folder has none, so its first cloud stands in."""
    path = folder / mapping.body.prototype
    if path.is_file():
        return np.asarray(read_ply(path).points, dtype=np.float32)
    if mapping.source.kind != "deepsoro":
        raise ConversionError(
            f"{path}: the body prototype named in the mapping is missing; give a PLY of the body's points"
        )
    for frame in converter.frames(calibration, None):
        for cloud in frame.clouds.values():
            points = np.asarray(cloud.points, dtype=np.float32)
            count = min(converter.options.prototype_points, len(points))
            keep = np.sort(np.random.default_rng(0).choice(len(points), size=count, replace=False))
            return points[keep]
    raise ConversionError(f"{converter.where}: no frame with a cloud to make the body prototype from")


def _body(mapping: CaptureMapping, folder: Path, options: ConvertOptions, prototype: npt.NDArray[np.float32]) -> Body:
    rest = read_ply(folder / mapping.body.rest_shape) if mapping.body.rest_shape else None
    return Body(
        name=options.body or mapping.body.name,
        size_mm=options.body_size_mm or mapping.body.size_mm,
        prototype=prototype,
        rest_shape=None if rest is None else np.asarray(rest.points, dtype=np.float32),
        rest_faces=None if rest is None or rest.faces is None else np.asarray(rest.faces, dtype=np.int32),
    )


def _session_info(plan: SessionPlan, options: ConvertOptions, report: SyncReport | None, single: bool) -> SessionInfo:
    session = plan.session
    metadata = dict(session.metadata)
    if session.capture_metadata:
        metadata["capture"] = dict(session.capture_metadata)
    metadata["source"] = plan.path.name
    if report is not None:
        metadata["sync"] = report.to_dict()
    return SessionInfo(
        id=(options.session_id if single and options.session_id else session.id),
        deformation=options.deformation or session.deformation,
        operator=options.operator if options.operator is not None else session.operator,
        date=session.date,
        notes=session.notes,
        metadata=metadata,
    )


def _same_calibration(first: _Calibration, other: _Calibration, where: str) -> None:
    pairs: list[tuple[InternalCamera | ExternalView, InternalCamera | ExternalView]] = [
        *zip(first.cameras, other.cameras, strict=True),
        *zip(first.views, other.views, strict=True),
    ]
    for a, b in pairs:
        if a.resolution != b.resolution or not np.allclose(a.intrinsics, b.intrinsics):
            raise ConversionError(
                f"{where}: calibration of {a.name} differs from the first session's; convert the sessions separately"
            )


def _append(
    session: SessionWriter, frame: Frame, plan: SessionPlan, options: ConvertOptions, bad: list[BadMessage]
) -> None:
    """Write one frame; a frame the writer refuses is named by its source and stamp, or skipped."""
    try:
        session.append(frame)
    except RecordError as error:
        if options.on_error == "skip":
            bad.append(BadMessage(str(plan.path), "frame", frame.time_ns, str(error)))
            return
        raise ConversionError(f"{plan.path}: frame at {frame.time_ns} ns was refused: {error}") from error


def _source_sha256(plans: Sequence[SessionPlan], mapping_file: Path | None) -> str:
    """sha256 over the mapping file and every recording, in session order."""
    digest = hashlib.sha256()
    if mapping_file is not None and mapping_file.is_file():
        digest.update(mapping_file.read_bytes())
    for plan in plans:
        digest.update(sha256_of_paths([plan.path]).encode("ascii"))
    return digest.hexdigest()


def _no_frames_error(where: str, report: SyncReport) -> ConversionError:
    others = [stream for stream in report.streams if stream.required and stream.stream != report.anchor]
    worst = min(others, key=lambda stream: stream.used, default=None)
    detail = "the anchor stream has no messages"
    if worst is not None:
        detail = f"stream {worst.stream!r} matched {worst.used} of {worst.messages} messages"
        if worst.closest_miss_ms is not None:
            detail += f", its nearest came {worst.closest_miss_ms:.3f} ms from an anchor"
    return ConversionError(
        f"{where}: no frame matched within {report.tolerance_ms:g} ms of {report.anchor!r} ({detail}); "
        "check the streams' clocks or raise --tolerance-ms"
    )


def convert(
    sources: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    *,
    mapping_path: str | os.PathLike[str] | None = None,
    options: ConvertOptions | None = None,
    progress: Callable[[int], None] | None = None,
    echo: Callable[[str], None] | None = None,
) -> ConversionResult:
    """Convert recordings (or one export folder) into the softprop dataset ``output``."""
    options = options or ConvertOptions()
    given_mapping = None if mapping_path is None else Path(mapping_path)
    mapping, folder, plans = plan_conversion([Path(source) for source in sources], given_mapping)
    source = SourceInfo(mapping.source.kind, _source_sha256(plans, given_mapping or folder / MAPPING_FILE))
    if options.session_id is not None and len(plans) != 1:
        raise ConversionError(f"--session-id names one session, but {len(plans)} recordings were given; drop it")
    bad: list[BadMessage] = []
    reports: dict[str, SyncReport] = {}
    bounds: list[npt.NDArray[np.float32]] = []
    writer: DatasetWriter | None = None
    first_calibration: _Calibration | None = None
    try:
        for plan in plans:
            converter = _SessionConverter(plan, mapping, options, bad)
            try:
                converter.check_topics()
                calibration = converter.calibration()
                if writer is None:
                    first_calibration = calibration
                    writer = DatasetWriter(
                        Path(output),
                        body=_body(mapping, folder, options, _prototype(mapping, folder, converter, calibration)),
                        cameras=calibration.cameras,
                        views=calibration.views,
                        normalization=Normalization(
                            np.asarray(mapping.body.normalization_center), mapping.body.normalization_scale
                        ),
                        source=source,
                        image_encoding=options.image_encoding,
                    ).open()
                elif first_calibration is not None:
                    _same_calibration(first_calibration, calibration, str(plan.path))
                info = _session_info(plan, options, None, len(plans) == 1)
                with writer.session(info) as session:
                    for frame in converter.frames(calibration, progress):
                        _append(session, frame, plan, options, bad)
                    report = converter.synchroniser.report()
                    if session.frame_count == 0 and converter.frames_without_tags:
                        raise ConversionError(
                            f"{plan.path}: no tag of the mapping's layout was seen in any of "
                            f"{converter.frames_without_tags} frames; check body.pose (family, size_mm, tag ids) "
                            "and that the views' colour images show the tags large enough (a tag needs about "
                            "15 pixels across)"
                        )
                    if session.frame_count == 0:
                        raise _no_frames_error(str(plan.path), report)
                    metadata = dict(_session_info(plan, options, report, len(plans) == 1).metadata)
                    if mapping.body.pose.source == "tag" and mapping.body.pose.topic is None:
                        metadata["frames_without_tags"] = converter.frames_without_tags
                        metadata["on_missing_tags"] = mapping.body.pose.on_missing
                    session.set_metadata(metadata)
                reports[info.id] = report
                bounds += converter.bounds
                if echo is not None:
                    echo(f"{plan.path}: session {info.id}")
                    for line in report.lines():
                        echo("  " + line)
                    if converter.views_without_color:
                        echo(f"  {converter.views_without_color} depth images without their colour image were left out")
                    if converter.frames_without_tags:
                        action = "dropped" if mapping.body.pose.on_missing == "drop" else "kept with an invalid pose"
                        echo(f"  {converter.frames_without_tags} frames without a tag in view were {action}")
            finally:
                converter.close()
        if writer is None:
            raise ConversionError(f"{folder}: the mapping lists no session to convert")
        if options.normalization == "data" and bounds:
            center, scale = normalization_for(bounds)
            writer.set_normalization(Normalization(center, scale))
        fingerprint = writer.fingerprint
        frames = writer.frame_count
        path = writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    return ConversionResult(path, fingerprint, frames, reports, tuple(bad))
