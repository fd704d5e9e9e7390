"""One body-frame record from one synchronised set of messages: the body's pose, then each view's cloud.

``FrameAssembler.frame`` takes the messages the synchroniser paired at one stamp (topic ->
message) and returns a :class:`~softprop_data.records.dataset.Frame`: the internal images as they
came, the body pose (tracked, from tags in the views' colour images, or the mapping's static
one), and each outside view's depth or cloud moved into the body frame, cleaned where the view's
``processing`` table asks; a cleaned view with its colour image (RGB-D) carries its pixel classes
(body / occluder / background, ``capture.cleaning.pixel_classes``), any other cleaned view its
visibility mask. It keeps the counts a conversion reports (frames without a tag, depth
images without their colour image) and each cloud's bounding box, for the normalization.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.capture.cleaning import ChromaKey, CleaningOptions, HsvRange, clean_view
from softprop_data.capture.depth import check_depth_size, depth_to_points
from softprop_data.capture.mapping import CaptureMapping, ProcessingMapping, ViewMapping
from softprop_data.capture.transforms import invert_rigid
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import BodyPose, ExternalView, Frame, ViewCloud
from softprop_data.records.messages import CloudMessage, DepthMessage, EncodedImage, ImageMessage, Message, PoseMessage

__all__ = ["Decoder", "FrameAssembler", "cleaning_options", "depth_scale_mm"]

Decoder = Callable[[bytes], npt.NDArray[np.uint8] | None]
"""JPEG or PNG bytes to RGB pixels, or None where they do not decode."""
Matrix = npt.NDArray[np.floating[Any]]
Located = tuple[npt.NDArray[np.float64], BodyPose | None]  # T_world_body, and what to store of it


class FrameAssembler:
    """Builds the body-frame records of one recording, frame by frame.

    ``views`` are the outside views' calibration records, in the mapping's view order; ``decode``
    turns an encoded colour image into pixels; ``where`` names the recording in errors.
    """

    def __init__(self, mapping: CaptureMapping, views: Sequence[ExternalView], decode: Decoder, where: str) -> None:
        self.mapping = mapping
        self.views = tuple(views)
        self.decode = decode
        self.where = where
        self.frames_without_tags = 0
        self.views_without_color = 0
        self.bounds: list[npt.NDArray[np.float32]] = []  # per cloud: its bounding box, for the normalization
        self._cleaning: dict[str, CleaningOptions] = {}

    def frame(self, time_ns: int, messages: dict[str, Message]) -> Frame | None:
        """The frame at ``time_ns``; None where tags define the pose, none is seen and the mapping drops it."""
        images = {}
        for camera in self.mapping.cameras:
            message = messages[camera.image]
            if not isinstance(message, ImageMessage):
                raise ConversionError(
                    f"{self.where}: topic {camera.image!r} carries {type(message).__name__}, not images"
                )
            images[camera.name] = message.image
        located = self._body_pose(time_ns, messages)
        if located is None:
            return None
        world_body, body_pose = located
        clouds: dict[str, ViewCloud] = {}
        if body_pose is not None and not body_pose.valid:
            return Frame(time_ns=time_ns, images=images, clouds=clouds, pose=body_pose)
        body_world = invert_rigid(world_body)
        for view, record in zip(self.mapping.views, self.views, strict=True):
            cloud = self._view_cloud(view, messages, record, body_world, time_ns)
            if cloud is not None:
                clouds[view.name] = cloud
                self.bounds.append(np.stack([cloud.points.min(axis=0), cloud.points.max(axis=0)]))
        return Frame(time_ns=time_ns, images=images, clouds=clouds, pose=body_pose)

    # -- the body's pose ------------------------------------------------------------------------

    def _body_pose(self, time_ns: int, messages: dict[str, Message]) -> Located | None:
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
            return self._tag_pose(time_ns, messages)
        if pose.T_world_body is None:
            raise ConversionError(
                f"{self.where}: the mapping gives no T_world_body and no pose topic; "
                "set [body.pose] T_world_body or a pose topic"
            )
        return np.asarray(pose.T_world_body, dtype=np.float64), None

    def _tag_pose(self, time_ns: int, messages: dict[str, Message]) -> Located | None:
        from softprop_data.capture.tags import detect_tags, estimate_body_pose

        pose = self.mapping.body.pose
        layout = {tag.id: tag.T_body_tag for tag in pose.tags}
        for view, record in zip(self.mapping.views, self.views, strict=True):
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

    # -- the views' clouds ----------------------------------------------------------------------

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
        where = f"{self.where}: view {view.name}, frame at {time_ns} ns"
        if isinstance(message, DepthMessage) and view.color is not None and color_image is None:
            self.views_without_color += 1  # colour and depth come as a pair; a lone depth image is left out
            return None
        if isinstance(message, DepthMessage) and view.processing is not None:
            return self._cleaned_cloud(view, message, record, color_image, body_view, where)
        if isinstance(message, DepthMessage):
            points, colors = _depth_points(view, message, record, color_image, where)
        elif isinstance(message, CloudMessage):
            points, colors = np.asarray(message.points, dtype=np.float64), message.colors
        else:
            raise ConversionError(
                f"{self.where}: topic {topic!r} carries {type(message).__name__}, not depth or clouds"
            )
        if len(points) == 0:
            return None
        body_points = points @ body_view[:3, :3].T + body_view[:3, 3]
        return ViewCloud(body_points.astype(np.float32), colors=colors)

    def _cleaned_cloud(
        self,
        view: ViewMapping,
        message: DepthMessage,
        record: ExternalView,
        color_image: npt.NDArray[np.uint8] | None,
        body_view: npt.NDArray[np.float64],
        where: str,
    ) -> ViewCloud | None:
        cleaned = clean_view(
            np.asarray(message.depth),
            depth_scale_mm(view, message),
            np.asarray(record.intrinsics),
            color_image,
            self._cleaning_options(view),
            body_view,
            width=record.resolution[0],
            height=record.resolution[1],
            where=where,
        )
        if len(cleaned.points_body) == 0:
            return None
        if cleaned.pixel_class is not None:  # RGB-D: the pixel classes (format 1.1) supersede the mask
            return ViewCloud(cleaned.points_body, colors=cleaned.colors, pixel_class=cleaned.pixel_class)
        return ViewCloud(cleaned.points_body, colors=cleaned.colors, visibility=cleaned.visibility)

    def _cleaning_options(self, view: ViewMapping) -> CleaningOptions:
        if view.name not in self._cleaning:
            self._cleaning[view.name] = cleaning_options(view.processing or ProcessingMapping(), view.color is not None)
        return self._cleaning[view.name]

    def _pixels(self, message: ImageMessage) -> npt.NDArray[np.uint8]:
        if isinstance(message.image, EncodedImage):
            pixels = self.decode(message.image.data)
            if pixels is None:
                raise ConversionError(
                    f"{self.where}: topic {message.stream!r} at {message.time_ns} ns: image does not decode"
                )
            return pixels
        return np.asarray(message.image)


def _depth_points(
    view: ViewMapping,
    message: DepthMessage,
    record: ExternalView,
    color_image: npt.NDArray[np.uint8] | None,
    where: str,
) -> tuple[npt.NDArray[Any], npt.NDArray[np.uint8] | None]:
    """A depth image back-projected in the view's frame, with each point's colour where the sizes agree."""
    depth = np.asarray(message.depth)
    check_depth_size(depth, *record.resolution, where)
    projection = depth_to_points(depth, depth_scale_mm(view, message), np.asarray(record.intrinsics))
    colors = None
    if color_image is not None and color_image.shape[:2] == depth.shape[:2]:
        colors = color_image[projection.rows, projection.columns]
    return projection.points, colors


def depth_scale_mm(view: ViewMapping, message: Message) -> float:
    """Integer depth is in the units the mapping's depth_scale_mm gives; float depth carries its own unit."""
    if isinstance(message, DepthMessage) and np.asarray(message.depth).dtype.kind in "iu":
        return float(view.depth_scale_mm)
    return float(message.depth_scale_mm) if isinstance(message, DepthMessage) else 1.0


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
