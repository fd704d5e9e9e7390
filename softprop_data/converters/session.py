"""One recording on its way to one session: its topics checked, its calibration read, its frames streamed.

``SessionConverter`` opens the recording's reader, checks that every topic the mapping names is
there, reads the first camera info of each camera and view into calibration records, then
streams the messages, on the common clock, through the synchroniser and the frame assembly
(``capture.assembly``), one body-frame record at a time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import TracebackType

import numpy as np
import numpy.typing as npt

from softprop_data.capture.assembly import FrameAssembler
from softprop_data.capture.mapping import CaptureMapping
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.plan import ConvertOptions, SessionPlan
from softprop_data.converters.sources import open_session_reader
from softprop_data.converters.sync import SyncedFrame, Synchroniser, SyncReport
from softprop_data.errors import ConversionError
from softprop_data.format.imagecodec import decode_image
from softprop_data.records.dataset import ExternalView, Frame, InternalCamera, Registration
from softprop_data.records.messages import CameraInfo, CloudMessage, Message

__all__ = ["Calibration", "SessionConverter"]

_DISTORTION_MODELS = {"plumb_bob", "rational_polynomial", "equidistant", "none"}


@dataclass(frozen=True)
class Calibration:
    """The calibration records of one recording: its internal cameras and its outside views."""

    cameras: tuple[InternalCamera, ...]
    views: tuple[ExternalView, ...]

    def check_same(self, other: Calibration, where: str) -> None:
        """Refuse a later session whose cameras or views differ from the first session's."""
        pairs: list[tuple[InternalCamera | ExternalView, InternalCamera | ExternalView]] = [
            *zip(self.cameras, other.cameras, strict=True),
            *zip(self.views, other.views, strict=True),
        ]
        for a, b in pairs:
            if a.resolution != b.resolution or not np.allclose(a.intrinsics, b.intrinsics):
                raise ConversionError(
                    f"{where}: calibration of {a.name} differs from the first session's; "
                    "convert the sessions separately"
                )


class SessionConverter:
    """Converts one recording: checks its topics, reads calibration, then streams frames. A context manager."""

    def __init__(
        self, plan: SessionPlan, mapping: CaptureMapping, options: ConvertOptions, bad: list[BadMessage]
    ) -> None:
        self.plan = plan
        self.mapping = mapping
        self.options = options
        self.where = str(plan.path)
        self.bad = bad
        self.assembler: FrameAssembler | None = None  # made anew by each frames()
        self.synchroniser: Synchroniser | None = None
        self.non_finite_points = 0  # cloud points the reader dropped for a NaN or inf, for the report
        reader_options = ReaderOptions(mapping.source.length_unit, options.on_error, bad.append)
        self.reader = open_session_reader(plan.path, mapping, reader_options, options.raw_pattern)

    def __enter__(self) -> SessionConverter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.reader.close()

    @property
    def frames_without_tags(self) -> int:
        return 0 if self.assembler is None else self.assembler.frames_without_tags

    @property
    def views_without_color(self) -> int:
        return 0 if self.assembler is None else self.assembler.views_without_color

    @property
    def bounds(self) -> list[npt.NDArray[np.float32]]:
        """Per cloud assembled: its bounding box (low, high), for the normalization."""
        return [] if self.assembler is None else self.assembler.bounds

    def report(self) -> SyncReport:
        """How the last frames() paired the streams."""
        if self.synchroniser is None:
            raise ConversionError(f"{self.where}: no frame was read yet, so there is no sync report")
        return self.synchroniser.report()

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

    def calibration(self) -> Calibration:
        """The cameras' and views' records, from the first camera info on each of their topics."""
        wanted = {camera.camera_info for camera in self.mapping.cameras} | {
            view.camera_info for view in self.mapping.views
        }
        infos = self.reader.first_camera_infos(wanted)
        for owner, topic in [(f"camera {c.name}", c.camera_info) for c in self.mapping.cameras] + [
            (f"depth view {v.name}", v.camera_info) for v in self.mapping.views
        ]:
            if topic not in infos:
                raise ConversionError(
                    f"{self.where}: intrinsics missing for {owner}: no camera info message on {topic!r}; "
                    "record the calibration or fix the mapping"
                )
        cameras = []
        for camera in self.mapping.cameras:
            info = infos[camera.camera_info]
            intrinsics, resolution, distortion = _lens(info)
            model = _distortion_model(info.distortion_model)
            cameras.append(
                InternalCamera(camera.name, intrinsics, resolution, np.asarray(camera.T_body_camera), distortion, model)
            )
        views = []
        for view in self.mapping.views:
            intrinsics, resolution, distortion = _lens(infos[view.camera_info])
            registration = Registration(view.registration.method, view.registration.fitness, view.registration.rmse_mm)
            extrinsics = np.asarray(view.T_world_view)
            views.append(
                ExternalView(
                    view.name, intrinsics, resolution, extrinsics, view.depth_scale_mm, distortion, registration
                )
            )
        return Calibration(tuple(cameras), tuple(views))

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

    def frames(self, calibration: Calibration, progress: Callable[[int], None] | None = None) -> Iterator[Frame]:
        """Every frame of the recording, from its first message; each call starts again from the beginning."""
        self.synchroniser = sync = self._synchroniser()
        self.assembler = assembler = FrameAssembler(self.mapping, calibration.views, decode_image, self.where)
        self.non_finite_points = 0
        for message in self._monotonic(self.reader.messages(sync.streams)):
            if isinstance(message, CloudMessage):
                self.non_finite_points += message.non_finite
            if progress is not None and message.stream == sync.anchor:
                progress(1)
            yield from _assembled(assembler, sync.push(message))
        yield from _assembled(assembler, sync.finish())


def _assembled(assembler: FrameAssembler, synced: Iterator[SyncedFrame]) -> Iterator[Frame]:
    for paired in synced:
        frame = assembler.frame(paired.time_ns, paired.messages)
        if frame is not None:
            yield frame


def _lens(info: CameraInfo) -> tuple[npt.NDArray[np.float64], tuple[int, int], npt.NDArray[np.float64]]:
    """Intrinsics, resolution and distortion coefficients of a camera info."""
    return (
        np.asarray(info.intrinsics),
        (info.width, info.height),
        np.asarray(info.distortion, dtype=np.float64).reshape(-1),
    )


def _distortion_model(name: str) -> str:
    return name if name in _DISTORTION_MODELS else "plumb_bob" if name in ("", "radtan") else "none"
