"""``DatasetWriter``: streams sessions of frames into a softprop file, atomically.

The file is built beside the destination under a hidden temporary name and renamed onto it
only when ``close()`` succeeds, so a crash or an error leaves the destination untouched.
Memory stays bounded: images go to disk frame by frame, small per-frame values in short batches.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Literal

import h5py
import numpy as np

from softprop_data._atomic import (
    is_storage_failure,
    refuse_existing,
    remove_stale_siblings,
    storage_error,
    temporary_sibling,
)
from softprop_data.errors import RecordError
from softprop_data.format.columns import STRING
from softprop_data.format.fingerprint import FingerprintHasher
from softprop_data.format.guarded_file import GuardedFile
from softprop_data.format.record_checks import check_header, check_name, check_normalization
from softprop_data.format.schema import load_schema
from softprop_data.format.session_writer import SessionWriter
from softprop_data.format.versions import BASE_VERSION
from softprop_data.records.dataset import (
    Body,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    SessionInfo,
    SourceInfo,
)

__all__ = ["HDF5_LIBVER", "DatasetWriter", "creation_time"]

HDF5_LIBVER = ("earliest", "v110")
"""Keep files readable by HDF5 1.10 tools (h5dump on Debian 12, MATLAB, older h5py)."""


def creation_time() -> datetime:
    """Now, or ``SOURCE_DATE_EPOCH`` where set (reproducible builds: same input, same bytes)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is not None and epoch.strip().isdigit():
        return datetime.fromtimestamp(int(epoch), tz=timezone.utc)
    return datetime.now(timezone.utc)


def _package_version() -> str:
    from softprop_data import __version__

    return __version__


class DatasetWriter:
    """Writes one softprop file: header records first, then one session at a time.

    >>> with DatasetWriter(path, body=..., cameras=[...], views=[...],
    ...                    normalization=..., source=...) as writer:       # doctest: +SKIP
    ...     with writer.session(SessionInfo("s01", "free")) as session:
    ...         for frame in frames:
    ...             session.append(frame)

    Frames may carry format 1.1 members: ``Frame.truth`` (the noiseless surface, stored under
    ``/sessions/{s}/truth`` with attribute ``source``, ``truth_source``: default the source kind) and
    ``ViewCloud.pixel_class``. ``/@schema_version`` is decided when the writer finishes: ``1.0.0`` when
    no 1.1 member was written (so such files are what 1.0 writers wrote), else the current version.

    ``image_encoding`` chooses how images are stored: ``raw`` (deflate-compressed pixels),
    ``png`` or ``jpeg``. Given arrays are encoded as needed; given ``EncodedImage`` bytes of the
    chosen encoding are stored as they are (after checking they decode to the camera's size).

    An existing destination is refused when the writer opens (``OutputExistsError``) unless
    ``overwrite`` is set; it is then replaced only when ``close()`` succeeds.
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
        overwrite: bool = False,
        truth_source: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self.where = str(self.path)
        self.schema = load_schema()
        check_header(
            self.where,
            self.schema,
            body=body,
            cameras=cameras,
            views=views,
            normalization=normalization,
            source=source,
            image_encoding=image_encoding,
        )
        self.body = body
        self.cameras = list(cameras)
        self.views = list(views)
        self.normalization = normalization
        self.source = source
        self.image_encoding = image_encoding
        self.compression_level = compression_level
        self.jpeg_quality = jpeg_quality
        self.truth_source = source.kind if truth_source is None else truth_source
        self.uses_format_1_1 = False
        self._temporary = temporary_sibling(self.path)
        self._file: h5py.File | None = None
        self._device: GuardedFile | None = None
        self._hasher = FingerprintHasher()
        self._session_ids: list[str] = []
        self._open_session: SessionWriter | None = None
        self.frame_count = 0

    # -- header ---------------------------------------------------------------------------

    def _write_header(self, root: h5py.File) -> None:
        root.attrs["schema"] = "softprop"
        root.attrs["schema_version"] = BASE_VERSION  # raised in close() where a 1.1 member was written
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

        root.create_group("sessions").attrs["order"] = np.array([], dtype=STRING)

    # -- life cycle -----------------------------------------------------------------------

    def open(self) -> DatasetWriter:
        if self._file is not None:
            return self
        refuse_existing(self.path, self.overwrite)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_siblings(self.path)
        try:
            self._device = GuardedFile(self._temporary)
            self._file = h5py.File(self._device, "w", libver=HDF5_LIBVER)
        except OSError as error:
            self.abort()
            raise RecordError(f"{self.where}: cannot create {self._temporary.name} beside it ({error})") from error
        with self.guard():
            self._write_header(self._file)
        return self

    @contextlib.contextmanager
    def guard(self) -> Iterator[None]:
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
            raise RecordError(f"{self.where}: the writer is not open; use it in a with block or call open()")
        return self._file

    def session(self, info: SessionInfo) -> SessionWriter:
        """Start the next session; finish it (``close()`` or leave its with block) before another."""
        root = self._root()
        if self._open_session is not None:
            raise RecordError(f"{self.where}: session {self._open_session.info.id!r} is still open; close it first")
        check_name("session", info.id, self.where)
        if info.id in self._session_ids:
            raise RecordError(f"{self.where}: session {info.id!r} was already written; give each session a new id")
        if info.deformation not in ("free", "compliant"):
            raise RecordError(
                f"{self.where}: session {info.id!r} deformation {info.deformation!r}; use free or compliant"
            )
        with self.guard():
            self._open_session = SessionWriter(
                self, root["sessions"].create_group(info.id), info, hasher=self._hasher, on_close=self._session_closed
            )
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
        self._root()["sessions"].attrs["order"] = np.array(self._session_ids, dtype=STRING)
        self.frame_count += session.frame_count
        self.uses_format_1_1 = self.uses_format_1_1 or session.uses_format_1_1

    def close(self) -> Path:
        """Finish the file: fingerprint, ``complete`` flag last, then rename onto the destination."""
        root = self._root()
        if self._open_session is not None:
            self._open_session.close()
        if not self._session_ids:
            self.abort()
            raise RecordError(f"{self.where}: no session was written; a dataset needs at least one frame")
        with self.guard():
            if self.uses_format_1_1:
                root.attrs["schema_version"] = self.schema.version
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
                f"{self.where}: cannot replace it with the new dataset ({error}); choose another path"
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
        center = check_normalization(normalization, self.where)
        with self.guard():
            root["normalization/center"][...] = center
            root["normalization/scale"][()] = float(normalization.scale)
        self.normalization = normalization

    @property
    def fingerprint(self) -> str:
        """The fingerprint of the frames written so far (final once closed)."""
        return self._hasher.hexdigest()
