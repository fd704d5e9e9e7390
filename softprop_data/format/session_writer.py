"""``SessionWriter``: checks each frame of one session, then appends it to the session's columns."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from types import TracebackType
from typing import Any, Protocol

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.errors import RecordError
from softprop_data.format.columns import BYTES, STRING, Column, PoseColumns, TruthColumns, ViewColumns
from softprop_data.format.fingerprint import FingerprintHasher, StoredImage
from softprop_data.format.imagecodec import decode_image, encode_image
from softprop_data.format.record_checks import finite_array, rigid_matrix
from softprop_data.format.schema import FormatSchema
from softprop_data.records.dataset import (
    Body,
    EncodedImage,
    ExternalView,
    Frame,
    Image,
    InternalCamera,
    PixelClass,
    SessionInfo,
    ViewCloud,
    frame_uid,
)
from softprop_data.textio import dumps_attribute_json

__all__ = ["SessionParent", "SessionWriter"]


class SessionParent(Protocol):
    """What a session needs of the file it is written into (``DatasetWriter`` is one): the header records, how
    to store images, and a guard around every write. The session writer knows nothing else of its parent, so
    imports run one way: ``writer`` -> ``session_writer``."""

    @property
    def where(self) -> str: ...
    @property
    def schema(self) -> FormatSchema: ...
    @property
    def body(self) -> Body: ...
    @property
    def cameras(self) -> Sequence[InternalCamera]: ...
    @property
    def views(self) -> Sequence[ExternalView]: ...
    @property
    def image_encoding(self) -> str: ...
    @property
    def compression_level(self) -> int: ...
    @property
    def jpeg_quality(self) -> int: ...
    @property
    def truth_source(self) -> str: ...
    def guard(self) -> AbstractContextManager[None]:
        """A context in which a write the device refuses drops the whole file (``StorageError``)."""
        ...


class SessionWriter:
    """Appends frames to one session; obtained from ``DatasetWriter.session``."""

    def __init__(
        self,
        writer: SessionParent,
        group: h5py.Group,
        info: SessionInfo,
        *,
        hasher: FingerprintHasher,
        on_close: Callable[[SessionWriter], None],
    ) -> None:
        self._writer = writer
        self._hasher = hasher
        self._on_close = on_close
        self._group = group
        self.info = info
        self.frame_count = 0
        self._last_time: int | None = None
        self._closed = False
        group.attrs["operator"] = info.operator
        group.attrs["date"] = info.date
        group.attrs["deformation"] = info.deformation
        group.attrs["notes"] = info.notes
        self.set_metadata(info.metadata)
        self._time = Column(group, "time_ns", np.int64)
        self._uid = Column(group, "frame_uid", STRING)
        self._images = {camera.name: self._image_column(camera) for camera in writer.cameras}
        self._clouds = {view.name: ViewColumns(group, view, writer.compression_level) for view in writer.views}
        self._pose: PoseColumns | None = None
        self._truth: TruthColumns | None = None

    def set_metadata(self, metadata: Mapping[str, Any]) -> None:
        """Replace the session's metadata, e.g. with a report known only after its frames are written."""
        where = f"{self._writer.where}: session {self.info.id!r} metadata (/sessions/{self.info.id}/@metadata)"
        self._group.attrs["metadata"] = dumps_attribute_json(dict(metadata), where=where, error=RecordError)

    def _image_column(self, camera: InternalCamera) -> Column:
        images = self._group.require_group("images")
        width, height = camera.resolution
        if self._writer.image_encoding == "raw":
            column = Column(
                images,
                camera.name,
                np.uint8,
                (int(height), int(width), 3),
                chunk_rows=1,
                flush_rows=1,
                compression="gzip",
                compression_opts=self._writer.compression_level,
            )
        else:
            column = Column(images, camera.name, BYTES, chunk_rows=64, flush_rows=16)
        column.dataset.attrs["encoding"] = self._writer.image_encoding
        return column

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is None:
            self.close()

    def _place(self, uid: str) -> str:
        return f"{self._writer.where}: frame {uid}"

    @property
    def uses_format_1_1(self) -> bool:
        """Whether the session stores a format 1.1 member (truth, or a view's pixel classes)."""
        return self._truth is not None or any(columns.has_pixel_class for columns in self._clouds.values())

    def append(self, frame: Frame, *, truth_held_out: bool = False) -> str:
        """Check and write one frame; returns its uid.

        ``truth_held_out`` marks a frame of a session with truth whose truth lives elsewhere (the labels
        of ``export-public``): it is stored as zeros with ``truth/present`` false; ``frame.truth`` must be None.
        """
        if self._closed:
            raise RecordError(f"{self._writer.where}: session {self.info.id!r} is closed; start a new session")
        uid = frame_uid(self.info.id, self.frame_count)
        place = self._place(uid)
        time_ns = self._check_time(frame.time_ns, place)
        stored_images = self._prepare_images(frame.images, place)
        clouds = self._prepare_clouds(frame.clouds, place)
        self._check_pose(frame, place)
        truth = self._check_truth(frame, truth_held_out, place)
        for view, columns in self._clouds.items():
            columns.check(clouds.get(view), place)
        # every check passed: only now does anything reach the file
        with self._writer.guard():
            self._write(uid, time_ns, frame, stored_images, clouds)
            if truth is not None or truth_held_out:
                if self._truth is None:
                    self._truth = TruthColumns(
                        self._group,
                        self._writer.truth_source,
                        len(truth if truth is not None else self._rest()),
                        self._writer.compression_level,
                    )
                self._truth.append(truth)
        self._hasher.add_frame(
            uid,
            stored_images,
            [(view, None if view not in clouds else clouds[view].points) for view in self._clouds],
        )
        self._last_time = time_ns
        self.frame_count += 1
        return uid

    def _write(
        self,
        uid: str,
        time_ns: int,
        frame: Frame,
        stored_images: list[tuple[str, StoredImage]],
        clouds: dict[str, ViewCloud],
    ) -> None:
        if self.frame_count == 0 and frame.pose is not None:
            self._pose = PoseColumns(self._group, frame.pose.source)
        self._time.append(np.array([time_ns], dtype=np.int64))
        self._uid.append([uid])
        for camera, (_encoding, payload) in stored_images:
            if isinstance(payload, np.ndarray):
                self._images[camera].append(payload[np.newaxis])
            else:
                self._images[camera].append([np.frombuffer(payload, dtype=np.uint8)])
        for view, columns in self._clouds.items():
            columns.append(clouds.get(view), self.frame_count, self._place(uid))
        if frame.pose is not None and self._pose is not None:
            self._pose.append(frame.pose)

    def _check_time(self, time_ns: Any, place: str) -> int:
        if isinstance(time_ns, bool) or not isinstance(time_ns, (int, np.integer)):
            raise RecordError(f"{place}: time_ns {time_ns!r} is not an integer; give nanoseconds as int")
        value = int(time_ns)
        if self._last_time is not None and value <= self._last_time:
            raise RecordError(
                f"{place}: time_ns {value} does not increase (previous frame {self._last_time}); "
                "sort frames by time and drop duplicates"
            )
        return value

    def _prepare_images(self, images: Mapping[str, Image], place: str) -> list[tuple[str, StoredImage]]:
        expected = [camera.name for camera in self._writer.cameras]
        if sorted(images) != sorted(expected):
            raise RecordError(f"{place}: images for cameras {sorted(images)}, expected exactly {expected}")
        return [(camera.name, self._store_image(camera, images[camera.name], place)) for camera in self._writer.cameras]

    def _store_image(self, camera: InternalCamera, image: Image, place: str) -> StoredImage:
        width, height = camera.resolution
        encoding = self._writer.image_encoding
        if isinstance(image, EncodedImage):
            pixels = decode_image(image.data)
            if pixels is None:
                raise RecordError(
                    f"{place}: camera {camera.name!r} {image.encoding} bytes do not decode; check the source"
                )
        else:
            pixels = np.asarray(image)
        if pixels.dtype != np.uint8 or pixels.shape != (height, width, 3):
            raise RecordError(
                f"{place}: camera {camera.name!r} image has shape {pixels.shape} and dtype {pixels.dtype}; "
                f"give ({height}, {width}, 3) uint8 RGB (resolution {width}x{height})"
            )
        if encoding == "raw":
            return ("raw", np.ascontiguousarray(pixels))
        if isinstance(image, EncodedImage) and image.encoding == encoding:
            return (encoding, image.data)
        return (encoding, encode_image(pixels, "jpeg" if encoding == "jpeg" else "png", self._writer.jpeg_quality))

    def _prepare_clouds(self, clouds: Mapping[str, ViewCloud], place: str) -> dict[str, ViewCloud]:
        unknown = sorted(set(clouds) - set(self._clouds))
        if unknown:
            raise RecordError(f"{place}: clouds for unknown views {unknown}; declared views are {list(self._clouds)}")
        prepared = {}
        for name, cloud in clouds.items():
            view = self._clouds[name].view
            points = finite_array(cloud.points, (None, 3), f"view {name!r} points", place)
            if len(points) == 0:
                raise RecordError(f"{place}: view {name!r} is present with no points; leave the view out of the frame")
            colors = None
            if cloud.colors is not None:
                colors = np.asarray(cloud.colors)
                if colors.dtype != np.uint8 or colors.shape != points.shape:
                    raise RecordError(f"{place}: view {name!r} colors must be ({len(points)}, 3) uint8 RGB")
            width, height = view.resolution
            where = f"{place}: view {name!r}"
            visibility = _view_mask(cloud.visibility, np.bool_, (height, width), f"{where} visibility", "bool mask")
            pixel_class = _view_mask(
                cloud.pixel_class, np.uint8, (height, width), f"{where} pixel_class", "uint8 mask of PixelClass values"
            )
            if pixel_class is not None and pixel_class.size and int(pixel_class.max()) > max(PixelClass):
                raise RecordError(
                    f"{place}: view {name!r} pixel_class holds {int(pixel_class.max())}; give PixelClass values "
                    "(0 background, 1 body, 2 occluder, 3 unknown)"
                )
            prepared[name] = ViewCloud(points.astype(np.float32), colors, visibility, pixel_class)
        return prepared

    def _rest(self) -> npt.NDArray[np.floating[Any]]:
        return np.asarray(self._writer.body.rest_shape)

    def _check_truth(self, frame: Frame, held_out: bool, place: str) -> npt.NDArray[np.float32] | None:
        """The frame's truth, float32 (R, 3), checked: all frames of a session have truth (or are held out) or none."""
        if held_out and frame.truth is not None:
            raise RecordError(f"{place}: truth given for a frame marked held out; give one or the other")
        given = frame.truth is not None or held_out
        if self.frame_count > 0 and given != (self._truth is not None):
            raise RecordError(
                f"{place}: truth given in some frames of session {self.info.id!r} but not others; "
                "give it in every frame of the session or in none"
            )
        if not given:
            return None
        body = self._writer.body
        if body.rest_shape is None or body.rest_faces is None:
            raise RecordError(
                f"{place}: truth needs the body's mesh; give Body(rest_shape=..., rest_faces=...) whose vertices "
                "the truth deforms"
            )
        if frame.truth is None:
            return None
        vertices = finite_array(
            frame.truth, (len(body.rest_shape), 3), "truth (a row per /body/rest_shape vertex)", place
        ).astype(np.float32)
        if not np.all(np.isfinite(vertices)):
            raise RecordError(f"{place}: truth holds values beyond float32; give vertices in mm")
        return vertices

    def _check_pose(self, frame: Frame, place: str) -> None:
        if self.frame_count > 0 and (frame.pose is None) != (self._pose is None):
            raise RecordError(
                f"{place}: body pose given in some frames of session {self.info.id!r} but not others; "
                "give a pose in every frame (valid=False where unmeasured) or in none"
            )
        if frame.pose is None:
            return
        sources = self._writer.schema.attribute("/sessions/{session}/pose", "source").enum or ()
        if frame.pose.source not in sources:
            raise RecordError(f"{place}: pose source {frame.pose.source!r}; use one of {list(sources)}")
        if self._pose is not None and frame.pose.source != self._group["pose"].attrs["source"]:
            raise RecordError(f"{place}: pose source {frame.pose.source!r} differs from the session's first frame")
        if frame.pose.valid:
            rigid_matrix(frame.pose.matrix, "body pose", place)

    def close(self) -> None:
        """Flush every column and hand the session back to the writer."""
        if self._closed:
            return
        if self.frame_count == 0:
            raise RecordError(f"{self._writer.where}: session {self.info.id!r} has no frames; write at least one")
        columns = [
            self._time,
            self._uid,
            *self._images.values(),
            *(self._pose.columns if self._pose else ()),
            *(self._truth.columns if self._truth else ()),
        ]
        with self._writer.guard():
            for column in columns:
                column.flush()
            for view_columns in self._clouds.values():
                view_columns.finish()
        self._closed = True
        self._on_close(self)


def _view_mask(
    mask: npt.ArrayLike | None, dtype: type[np.generic], shape: tuple[int, int], what: str, kind: str
) -> npt.NDArray[Any] | None:
    """A per-pixel mask of a view as given, or None; refused unless it is ``shape`` of ``dtype``."""
    if mask is None:
        return None
    array = np.asarray(mask)
    if array.dtype != dtype or array.shape != shape:
        raise RecordError(f"{what} has shape {array.shape} and dtype {array.dtype}; give a {shape} {kind}")
    return array
