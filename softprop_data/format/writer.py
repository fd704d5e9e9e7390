"""``DatasetWriter``: streams sessions of frames into a softprop file, atomically.

The file is built beside the destination under a hidden temporary name and renamed onto it
only when ``close()`` succeeds, so a crash or an error leaves the destination untouched.
Memory stays bounded: images go to disk frame by frame, small per-frame values in short batches.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data._atomic import is_storage_failure, remove_stale_siblings, storage_error, temporary_sibling
from softprop_data.errors import RecordError
from softprop_data.format.checks import rigid_problem
from softprop_data.format.fingerprint import FingerprintHasher, StoredImage
from softprop_data.format.guarded_file import GuardedFile
from softprop_data.format.imagecodec import decode_image, encode_image
from softprop_data.format.schema import load_schema
from softprop_data.records.dataset import (
    NAME_PATTERN,
    Body,
    BodyPose,
    EncodedImage,
    ExternalView,
    Frame,
    Image,
    InternalCamera,
    Normalization,
    SessionInfo,
    SourceInfo,
    ViewCloud,
    frame_uid,
)

__all__ = ["HDF5_LIBVER", "DatasetWriter", "SessionWriter"]

HDF5_LIBVER = ("earliest", "v110")
"""Keep files readable by HDF5 1.10 tools (h5dump on Debian 12, MATLAB, older h5py)."""

_SMALL_ROWS_PER_FLUSH = 256
_POINTS_PER_CHUNK = 32768
_STRING = h5py.string_dtype("utf-8")
_BYTES = h5py.vlen_dtype(np.uint8)


def creation_time() -> datetime:
    """Now, or ``SOURCE_DATE_EPOCH`` where set (reproducible builds: same input, same bytes)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is not None and epoch.strip().isdigit():
        return datetime.fromtimestamp(int(epoch), tz=timezone.utc)
    return datetime.now(timezone.utc)


def _package_version() -> str:
    from softprop_data import __version__

    return __version__


class _Column:
    """An extendable dataset written in batches along its first axis."""

    def __init__(
        self,
        group: h5py.Group,
        name: str,
        dtype: Any,
        row_shape: tuple[int, ...] = (),
        chunk_rows: int = 4096,
        initial_rows: int = 0,
        flush_rows: int = _SMALL_ROWS_PER_FLUSH,
        **filters: Any,
    ) -> None:
        self.dataset = group.create_dataset(
            name,
            shape=(initial_rows, *row_shape),
            maxshape=(None, *row_shape),
            dtype=dtype,
            chunks=(chunk_rows, *row_shape),
            **filters,
        )
        self._pending: list[Any] = []
        self._pending_rows = 0
        self._flush_rows = flush_rows

    def __len__(self) -> int:
        return int(self.dataset.shape[0]) + self._pending_rows

    def append(self, rows: Any) -> None:
        self._pending.append(rows)
        self._pending_rows += len(rows)
        if self._pending_rows >= self._flush_rows:
            self.flush()

    def flush(self) -> None:
        if not self._pending:
            return
        start = int(self.dataset.shape[0])
        if self.dataset.dtype == _BYTES or h5py.check_string_dtype(self.dataset.dtype):
            block: Any = [item for rows in self._pending for item in rows]
        else:
            block = np.concatenate(self._pending, axis=0)
        self.dataset.resize(start + self._pending_rows, axis=0)
        if isinstance(block, list):
            for offset, item in enumerate(block):
                self.dataset[start + offset] = item
        else:
            self.dataset[start:] = block
        self._pending, self._pending_rows = [], 0


def _check_name(kind: str, name: str, where: str) -> None:
    if not NAME_PATTERN.fullmatch(name):
        raise RecordError(
            f"{where}: {kind} name {name!r} is not allowed; use 1-64 letters, digits, '_', '.' or '-', "
            "starting with a letter or digit"
        )


def _check_unique(kind: str, names: Sequence[str], where: str) -> None:
    for name in names:
        _check_name(kind, name, where)
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise RecordError(f"{where}: {kind} names {duplicates} are given twice; name each once")


def _finite_array(value: Any, shape: tuple[int | None, ...], what: str, where: str) -> npt.NDArray[np.float64]:
    array = np.asarray(value)
    if (
        array.dtype.kind not in "fiu"
        or array.ndim != len(shape)
        or any(expected is not None and size != expected for size, expected in zip(array.shape, shape, strict=True))
    ):
        wanted = tuple("N" if size is None else size for size in shape)
        raise RecordError(
            f"{where}: {what} has shape {array.shape} and dtype {array.dtype}; give a numeric {wanted} array"
        )
    if not np.all(np.isfinite(array)):
        raise RecordError(f"{where}: {what} holds NaN or infinite values; remove them before writing")
    return array.astype(np.float64, copy=False)


def _rigid(value: Any, what: str, where: str) -> npt.NDArray[np.float64]:
    matrix = _finite_array(value, (4, 4), what, where)
    problem = rigid_problem(matrix)
    if problem is not None:
        raise RecordError(f"{where}: {what} {problem}; give a rigid transform (orthonormal rotation, mm translation)")
    return matrix


def _check_faces(value: Any, vertices: int, where: str) -> None:
    faces = np.asarray(value)
    if faces.ndim != 2 or faces.shape[1:] != (3,) or faces.dtype.kind not in "iu":
        raise RecordError(f"{where}: /body/rest_faces has shape {faces.shape}; give (F, 3) integer vertex indices")
    if faces.size and (int(faces.min()) < 0 or int(faces.max()) >= vertices):
        raise RecordError(
            f"{where}: /body/rest_faces indexes vertices outside 0..{vertices - 1} of /body/rest_shape; "
            "check the rest shape's triangles"
        )


def _resolution(value: tuple[int, int], what: str, where: str) -> npt.NDArray[np.int32]:
    array = np.asarray(value)
    if array.shape != (2,) or array.dtype.kind not in "iu" or np.any(array <= 0):
        raise RecordError(f"{where}: {what} resolution {value!r} must be (width, height) in positive pixels")
    return array.astype(np.int32)


class DatasetWriter:
    """Writes one softprop file: header records first, then one session at a time.

    >>> with DatasetWriter(path, body=..., cameras=[...], views=[...],
    ...                    normalization=..., source=...) as writer:       # doctest: +SKIP
    ...     with writer.session(SessionInfo("s01", "free")) as session:
    ...         for frame in frames:
    ...             session.append(frame)

    ``image_encoding`` chooses how images are stored: ``raw`` (deflate-compressed pixels),
    ``png`` or ``jpeg``. Given arrays are encoded as needed; given ``EncodedImage`` bytes of the
    chosen encoding are stored as they are (after checking they decode to the camera's size).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        body: Body,
        cameras: Sequence[InternalCamera],
        views: Sequence[ExternalView],
        normalization: Normalization,
        source: SourceInfo,
        image_encoding: Literal["raw", "jpeg", "png"] = "raw",
        compression_level: int = 4,
        jpeg_quality: int = 95,
    ) -> None:
        self.path = Path(path)
        self._where = str(self.path)
        self._schema = load_schema()
        self._check_header(body, cameras, views, normalization, source, image_encoding)
        self.body = body
        self.cameras = list(cameras)
        self.views = list(views)
        self.normalization = normalization
        self.source = source
        self.image_encoding = image_encoding
        self.compression_level = compression_level
        self.jpeg_quality = jpeg_quality
        self._temporary = temporary_sibling(self.path)
        self._file: h5py.File | None = None
        self._device: GuardedFile | None = None
        self._hasher = FingerprintHasher()
        self._session_ids: list[str] = []
        self._open_session: SessionWriter | None = None
        self.frame_count = 0

    # -- header ---------------------------------------------------------------------------

    def _check_header(
        self,
        body: Body,
        cameras: Sequence[InternalCamera],
        views: Sequence[ExternalView],
        normalization: Normalization,
        source: SourceInfo,
        image_encoding: str,
    ) -> None:
        where = self._where
        if image_encoding not in ("raw", "jpeg", "png"):
            raise RecordError(f"{where}: image_encoding {image_encoding!r}; use raw, jpeg or png")
        if not cameras or not views:
            raise RecordError(f"{where}: a dataset needs at least one internal camera and one external view")
        _check_unique("camera", [camera.name for camera in cameras], where)
        _check_unique("view", [view.name for view in views], where)
        if not (np.isfinite(body.size_mm) and body.size_mm > 0):
            raise RecordError(f"{where}: /body size_mm is {body.size_mm}; give the body's size in mm (> 0)")
        _finite_array(body.prototype, (None, 3), "/body/prototype", where)
        if len(body.prototype) == 0:
            raise RecordError(f"{where}: /body/prototype is empty; give at least one prototype point")
        if body.rest_shape is not None:
            _finite_array(body.rest_shape, (None, 3), "/body/rest_shape", where)
        if body.rest_faces is not None:
            _check_faces(body.rest_faces, 0 if body.rest_shape is None else len(body.rest_shape), where)
        if not (np.isfinite(normalization.scale) and normalization.scale > 0):
            raise RecordError(f"{where}: /normalization scale is {normalization.scale}; give a positive size in mm")
        _finite_array(normalization.center, (3,), "/normalization/center", where)
        kinds = self._schema.attribute("/", "source_kind").enum or ()
        if source.kind not in kinds:
            raise RecordError(f"{where}: source kind {source.kind!r} is not one of {list(kinds)}")
        if len(source.sha256) != 64 or any(char not in "0123456789abcdef" for char in source.sha256):
            raise RecordError(f"{where}: source sha256 {source.sha256!r} is not 64 lowercase hex digits")
        for camera in cameras:
            place = f"{where}: /cameras/internal/{camera.name}"
            _finite_array(camera.intrinsics, (3, 3), "intrinsics", place)
            _resolution(camera.resolution, "camera", place)
            _rigid(camera.pose, "pose", place)
        for view in views:
            place = f"{where}: /cameras/external/{view.name}"
            _finite_array(view.intrinsics, (3, 3), "intrinsics", place)
            _resolution(view.resolution, "view", place)
            _rigid(view.extrinsics, "extrinsics", place)
            if not (np.isfinite(view.depth_scale_mm) and view.depth_scale_mm > 0):
                raise RecordError(f"{place}: depth_scale_mm is {view.depth_scale_mm}; give mm per depth unit (> 0)")

    def _write_header(self, root: h5py.File) -> None:
        root.attrs["schema"] = "softprop"
        root.attrs["schema_version"] = self._schema.version
        root.attrs["writer"] = f"softprop-data {_package_version()}"
        root.attrs["writer_version"] = _package_version()
        root.attrs["created_utc"] = creation_time().strftime("%Y-%m-%dT%H:%M:%S.%fZ")
        if self.source.name is not None:
            root.attrs["name"] = self.source.name
        root.attrs["source_kind"] = self.source.kind
        root.attrs["source_sha256"] = self.source.sha256
        root.attrs["complete"] = False

        normalization = root.create_group("normalization")
        normalization.create_dataset("center", data=np.asarray(self.normalization.center, dtype=np.float64))
        normalization.create_dataset("scale", data=np.float64(self.normalization.scale))

        body = root.create_group("body")
        body.attrs["name"] = self.body.name
        body.attrs["size_mm"] = float(self.body.size_mm)
        body.create_dataset("prototype", data=np.asarray(self.body.prototype, dtype=np.float32))
        if self.body.rest_shape is not None:
            body.create_dataset("rest_shape", data=np.asarray(self.body.rest_shape, dtype=np.float32))
        if self.body.rest_faces is not None:
            body.create_dataset("rest_faces", data=np.asarray(self.body.rest_faces, dtype=np.int32))

        internal = root.create_group("cameras/internal")
        internal.attrs["order"] = [camera.name for camera in self.cameras]
        for camera in self.cameras:
            group = internal.create_group(camera.name)
            group.attrs["distortion_model"] = camera.distortion_model
            group.create_dataset("intrinsics", data=np.asarray(camera.intrinsics, dtype=np.float64))
            group.create_dataset("distortion", data=np.asarray(camera.distortion, dtype=np.float64).reshape(-1))
            group.create_dataset("resolution", data=np.asarray(camera.resolution, dtype=np.int32))
            group.create_dataset("pose", data=np.asarray(camera.pose, dtype=np.float64))

        external = root.create_group("cameras/external")
        external.attrs["order"] = [view.name for view in self.views]
        for view in self.views:
            group = external.create_group(view.name)
            group.attrs["depth_scale_mm"] = float(view.depth_scale_mm)
            group.attrs["registration_method"] = view.registration.method
            if view.registration.fitness is not None:
                group.attrs["registration_fitness"] = float(view.registration.fitness)
            if view.registration.rmse_mm is not None:
                group.attrs["registration_rmse_mm"] = float(view.registration.rmse_mm)
            group.create_dataset("intrinsics", data=np.asarray(view.intrinsics, dtype=np.float64))
            if view.distortion is not None:
                group.create_dataset("distortion", data=np.asarray(view.distortion, dtype=np.float64).reshape(-1))
            group.create_dataset("resolution", data=np.asarray(view.resolution, dtype=np.int32))
            group.create_dataset("extrinsics", data=np.asarray(view.extrinsics, dtype=np.float64))

        root.create_group("sessions").attrs["order"] = np.array([], dtype=_STRING)

    # -- life cycle -----------------------------------------------------------------------

    def open(self) -> DatasetWriter:
        if self._file is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_siblings(self.path)
        try:
            self._device = GuardedFile(self._temporary)
            self._file = h5py.File(self._device, "w", libver=HDF5_LIBVER)
        except OSError as error:
            self.abort()
            raise RecordError(f"{self._where}: cannot create {self._temporary.name} beside it ({error})") from error
        with self._guard():
            self._write_header(self._file)
        return self

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        """A write the device refused (full, quota, size limit, I/O error) drops the file: ``StorageError``."""
        try:
            yield
        except (OSError, RuntimeError) as error:
            if not is_storage_failure(error):
                raise
            self.abort()
            raise storage_error(self.path, error) from error
        failure = None if self._device is None else self._device.failure
        if failure is not None:
            self.abort()
            raise storage_error(self.path, failure) from failure

    def __enter__(self) -> DatasetWriter:
        return self.open()

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    def _root(self) -> h5py.File:
        if self._file is None:
            raise RecordError(f"{self._where}: the writer is not open; use it in a with block or call open()")
        return self._file

    def session(self, info: SessionInfo) -> SessionWriter:
        """Start the next session; finish it (``close()`` or leave its with block) before another."""
        root = self._root()
        if self._open_session is not None:
            raise RecordError(f"{self._where}: session {self._open_session.info.id!r} is still open; close it first")
        _check_name("session", info.id, self._where)
        if info.id in self._session_ids:
            raise RecordError(f"{self._where}: session {info.id!r} was already written; give each session a new id")
        if info.deformation not in ("free", "compliant"):
            raise RecordError(
                f"{self._where}: session {info.id!r} deformation {info.deformation!r}; use free or compliant"
            )
        with self._guard():
            self._open_session = SessionWriter(self, root["sessions"].create_group(info.id), info)
        return self._open_session

    def write_session(self, info: SessionInfo, frames: Iterable[Frame]) -> int:
        """Write a whole session from an iterable of frames; returns the number of frames."""
        with self.session(info) as session:
            for frame in frames:
                session.append(frame)
            return session.frame_count

    def _session_closed(self, session: SessionWriter) -> None:
        self._open_session = None
        self._session_ids.append(session.info.id)
        self._root()["sessions"].attrs["order"] = np.array(self._session_ids, dtype=_STRING)
        self.frame_count += session.frame_count

    def close(self) -> Path:
        """Finish the file: fingerprint, ``complete`` flag last, then rename onto the destination."""
        root = self._root()
        if self._open_session is not None:
            self._open_session.close()
        if not self._session_ids:
            self.abort()
            raise RecordError(f"{self._where}: no session was written; a dataset needs at least one frame")
        with self._guard():
            root.attrs["fingerprint"] = self._hasher.hexdigest()
            root.flush()
            root.attrs["complete"] = True
            root.close()
            self._file = None
            if self._device is not None:
                self._device.sync()
        if self._device is not None:
            self._device.close()
            self._device = None
        try:
            os.replace(self._temporary, self.path)
        except OSError as error:
            self._temporary.unlink(missing_ok=True)
            raise RecordError(
                f"{self._where}: cannot replace it with the new dataset ({error}); choose another path"
            ) from error
        return self.path

    def abort(self) -> None:
        """Drop the temporary file; the destination is left as it was."""
        if self._file is not None:
            try:
                self._file.close()
            except (OSError, RuntimeError):
                pass  # the file is deleted below either way
            finally:
                self._file = None
        if self._device is not None:
            self._device.close()
            self._device = None
        self._temporary.unlink(missing_ok=True)

    def set_normalization(self, normalization: Normalization) -> None:
        """Replace ``/normalization`` before closing, e.g. with one computed from every cloud written."""
        root = self._root()
        if not (np.isfinite(normalization.scale) and normalization.scale > 0):
            raise RecordError(
                f"{self._where}: /normalization scale is {normalization.scale}; give a positive size in mm"
            )
        center = _finite_array(normalization.center, (3,), "/normalization/center", self._where)
        with self._guard():
            root["normalization/center"][...] = center
            root["normalization/scale"][()] = float(normalization.scale)
        self.normalization = normalization

    @property
    def fingerprint(self) -> str:
        """The fingerprint of the frames written so far (final once closed)."""
        return self._hasher.hexdigest()


class SessionWriter:
    """Appends frames to one session; obtained from ``DatasetWriter.session``."""

    def __init__(self, writer: DatasetWriter, group: h5py.Group, info: SessionInfo) -> None:
        self._writer = writer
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
        self._time = _Column(group, "time_ns", np.int64)
        self._uid = _Column(group, "frame_uid", _STRING)
        self._images = {camera.name: self._image_column(camera) for camera in writer.cameras}
        self._clouds = {view.name: _ViewColumns(group, view, writer.compression_level) for view in writer.views}
        self._pose: dict[str, _Column] | None = None

    def set_metadata(self, metadata: Mapping[str, Any]) -> None:
        """Replace the session's metadata, e.g. with a report known only after its frames are written."""
        try:
            self._group.attrs["metadata"] = json.dumps(dict(metadata), sort_keys=True)
        except TypeError as error:
            raise RecordError(
                f"{self._writer._where}: session {self.info.id!r} metadata is not JSON-serialisable ({error})"
            ) from error

    def _image_column(self, camera: InternalCamera) -> _Column:
        images = self._group.require_group("images")
        width, height = camera.resolution
        if self._writer.image_encoding == "raw":
            column = _Column(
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
            column = _Column(images, camera.name, _BYTES, chunk_rows=64, flush_rows=16)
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
        return f"{self._writer._where}: frame {uid}"

    def append(self, frame: Frame) -> str:
        """Check and write one frame; returns its uid."""
        if self._closed:
            raise RecordError(f"{self._writer._where}: session {self.info.id!r} is closed; start a new session")
        uid = frame_uid(self.info.id, self.frame_count)
        place = self._place(uid)
        time_ns = self._check_time(frame.time_ns, place)
        stored_images = self._prepare_images(frame.images, place)
        clouds = self._prepare_clouds(frame.clouds, place)
        self._check_pose(frame, place)
        for view, columns in self._clouds.items():
            columns.check(clouds.get(view), place)
        # every check passed: only now does anything reach the file
        with self._writer._guard():
            self._write(uid, time_ns, frame, stored_images, clouds)
        self._writer._hasher.add_frame(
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
            self._pose = self._pose_columns(frame.pose.source)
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
            self._append_pose(frame.pose, self._pose)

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
            points = _finite_array(cloud.points, (None, 3), f"view {name!r} points", place)
            if len(points) == 0:
                raise RecordError(f"{place}: view {name!r} is present with no points; leave the view out of the frame")
            colors = None
            if cloud.colors is not None:
                colors = np.asarray(cloud.colors)
                if colors.dtype != np.uint8 or colors.shape != points.shape:
                    raise RecordError(f"{place}: view {name!r} colors must be ({len(points)}, 3) uint8 RGB")
            visibility = None
            if cloud.visibility is not None:
                visibility = np.asarray(cloud.visibility)
                width, height = view.resolution
                if visibility.dtype != np.bool_ or visibility.shape != (height, width):
                    raise RecordError(
                        f"{place}: view {name!r} visibility has shape {visibility.shape} and dtype "
                        f"{visibility.dtype}; give a ({height}, {width}) bool mask"
                    )
            prepared[name] = ViewCloud(points.astype(np.float32), colors, visibility)
        return prepared

    def _check_pose(self, frame: Frame, place: str) -> None:
        if self.frame_count > 0 and (frame.pose is None) != (self._pose is None):
            raise RecordError(
                f"{place}: body pose given in some frames of session {self.info.id!r} but not others; "
                "give a pose in every frame (valid=False where unmeasured) or in none"
            )
        if frame.pose is None:
            return
        sources = self._writer._schema.attribute("/sessions/{session}/pose", "source").enum or ()
        if frame.pose.source not in sources:
            raise RecordError(f"{place}: pose source {frame.pose.source!r}; use one of {list(sources)}")
        if self._pose is not None and frame.pose.source != self._group["pose"].attrs["source"]:
            raise RecordError(f"{place}: pose source {frame.pose.source!r} differs from the session's first frame")
        if frame.pose.valid:
            _rigid(frame.pose.matrix, "body pose", place)

    def _pose_columns(self, source: str) -> dict[str, _Column]:
        group = self._group.create_group("pose")
        group.attrs["source"] = source
        return {
            "matrix": _Column(group, "matrix", np.float64, (4, 4), chunk_rows=1024),
            "valid": _Column(group, "valid", np.bool_),
            "reprojection_error_px": _Column(group, "reprojection_error_px", np.float32),
            "tags_seen": _Column(group, "tags_seen", _STRING),
        }

    @staticmethod
    def _append_pose(pose: BodyPose, columns: dict[str, _Column]) -> None:
        matrix = np.asarray(pose.matrix, dtype=np.float64) if pose.valid else np.eye(4)
        columns["matrix"].append(matrix[np.newaxis])
        columns["valid"].append(np.array([pose.valid]))
        columns["reprojection_error_px"].append(np.array([pose.reprojection_error_px], dtype=np.float32))
        columns["tags_seen"].append([",".join(str(tag) for tag in pose.tags_seen)])

    def close(self) -> None:
        """Flush every column and hand the session back to the writer."""
        if self._closed:
            return
        if self.frame_count == 0:
            raise RecordError(f"{self._writer._where}: session {self.info.id!r} has no frames; write at least one")
        columns = [self._time, self._uid, *self._images.values(), *(self._pose or {}).values()]
        with self._writer._guard():
            for column in columns:
                column.flush()
            for view_columns in self._clouds.values():
                view_columns.finish()
        self._closed = True
        self._writer._session_closed(self)


class _ViewColumns:
    """points/offsets/present (+ optional colors, visibility) of one view in one session."""

    def __init__(self, session: h5py.Group, view: ExternalView, compression_level: int) -> None:
        self.view = view
        self._group = session.require_group("clouds").create_group(view.name)
        self._compression: dict[str, Any] = {
            "compression": "gzip",
            "compression_opts": compression_level,
            "shuffle": True,
        }
        self._points = _Column(
            self._group,
            "points",
            np.float32,
            (3,),
            chunk_rows=_POINTS_PER_CHUNK,
            flush_rows=_POINTS_PER_CHUNK,
            **self._compression,
        )
        self._offsets = _Column(self._group, "offsets", np.int64, initial_rows=1)  # offsets[0] = 0 by fill value
        self._present = _Column(self._group, "present", np.bool_)
        self._colors: _Column | None = None
        self._visibility: _Column | None = None
        self._seen_present = False
        self._total = 0

    def check(self, cloud: ViewCloud | None, place: str) -> None:
        """Colours and visibility are all-or-nothing over the present frames of a view."""
        if cloud is None or not self._seen_present:
            return
        for what, given, column in (
            ("colors", cloud.colors, self._colors),
            ("visibility", cloud.visibility, self._visibility),
        ):
            if (given is None) != (column is None):
                raise RecordError(
                    f"{place}: view {self.view.name!r} {what} given in some present frames but not others; "
                    "give them in every frame where the view is present, or in none"
                )

    def append(self, cloud: ViewCloud | None, frame_index: int, place: str) -> None:
        if cloud is not None:
            if not self._seen_present:
                self._create_optional(cloud, frame_index)
            self._points.append(cloud.points)
            self._total += len(cloud.points)
            self._seen_present = True
        if self._colors is not None:
            self._colors.append(
                cloud.colors if cloud is not None and cloud.colors is not None else np.zeros((0, 3), np.uint8)
            )
        if self._visibility is not None:
            width, height = self.view.resolution
            mask = cloud.visibility if cloud is not None else None
            self._visibility.append((np.zeros((height, width), np.bool_) if mask is None else mask)[np.newaxis])
        self._offsets.append(np.array([self._total], dtype=np.int64))
        self._present.append(np.array([cloud is not None]))

    def _create_optional(self, cloud: ViewCloud, frame_index: int) -> None:
        """The first present frame decides whether the view stores colours and visibility."""
        if cloud.colors is not None:
            self._colors = _Column(
                self._group,
                "colors",
                np.uint8,
                (3,),
                chunk_rows=_POINTS_PER_CHUNK,
                flush_rows=_POINTS_PER_CHUNK,
                **self._compression,
            )
        if cloud.visibility is not None:
            width, height = self.view.resolution
            self._visibility = _Column(
                self._group,
                "visibility",
                np.bool_,
                (height, width),
                chunk_rows=1,
                flush_rows=1,
                initial_rows=frame_index,
                **self._compression,
            )

    def finish(self) -> None:
        for column in (self._points, self._offsets, self._present, self._colors, self._visibility):
            if column is not None:
                column.flush()
