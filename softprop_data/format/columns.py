"""Extendable HDF5 columns that a session is written into, batch by batch along their first axis."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.errors import RecordError
from softprop_data.records.dataset import BodyPose, ExternalView, ViewCloud

__all__ = ["BYTES", "POINTS_PER_CHUNK", "STRING", "Column", "PoseColumns", "TruthColumns", "ViewColumns", "deflate"]

SMALL_ROWS_PER_FLUSH = 256
POINTS_PER_CHUNK = 32768
STRING = h5py.string_dtype("utf-8")
BYTES = h5py.vlen_dtype(np.uint8)


class Column:
    """An extendable dataset written in batches along its first axis."""

    def __init__(
        self,
        group: h5py.Group,
        name: str,
        dtype: Any,
        row_shape: tuple[int, ...] = (),
        chunk_rows: int = 4096,
        initial_rows: int = 0,
        flush_rows: int = SMALL_ROWS_PER_FLUSH,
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
        if self.dataset.dtype == BYTES or h5py.check_string_dtype(self.dataset.dtype):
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


def deflate(level: int) -> dict[str, Any]:
    """The filters of every compressed column: deflate (gzip) at ``level``, with the shuffle filter."""
    return {"compression": "gzip", "compression_opts": level, "shuffle": True}


class ViewColumns:
    """points/offsets/present (+ optional colors, visibility, pixel_class) of one view in one session."""

    def __init__(self, session: h5py.Group, view: ExternalView, compression_level: int) -> None:
        self.view = view
        self._group = session.require_group("clouds").create_group(view.name)
        self._compression = deflate(compression_level)
        self._points = Column(
            self._group,
            "points",
            np.float32,
            (3,),
            chunk_rows=POINTS_PER_CHUNK,
            flush_rows=POINTS_PER_CHUNK,
            **self._compression,
        )
        self._offsets = Column(self._group, "offsets", np.int64, initial_rows=1)  # offsets[0] = 0 by fill value
        self._present = Column(self._group, "present", np.bool_)
        self._colors: Column | None = None
        self._visibility: Column | None = None
        self._pixel_class: Column | None = None
        self._seen_present = False
        self._total = 0

    @property
    def has_pixel_class(self) -> bool:
        """Whether the view stores pixel classes (a format 1.1 member)."""
        return self._pixel_class is not None

    def check(self, cloud: ViewCloud | None, place: str) -> None:
        """Colours, visibility and pixel classes are all-or-nothing over the present frames of a view."""
        if cloud is None or not self._seen_present:
            return
        for what, given, column in (
            ("colors", cloud.colors, self._colors),
            ("visibility", cloud.visibility, self._visibility),
            ("pixel_class", cloud.pixel_class, self._pixel_class),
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
        width, height = self.view.resolution
        if self._visibility is not None:
            mask = cloud.visibility if cloud is not None else None
            self._visibility.append((np.zeros((height, width), np.bool_) if mask is None else mask)[np.newaxis])
        if self._pixel_class is not None:
            classes = cloud.pixel_class if cloud is not None else None
            self._pixel_class.append((np.zeros((height, width), np.uint8) if classes is None else classes)[np.newaxis])
        self._offsets.append(np.array([self._total], dtype=np.int64))
        self._present.append(np.array([cloud is not None]))

    def _create_optional(self, cloud: ViewCloud, frame_index: int) -> None:
        """The first present frame decides whether the view stores colours, visibility and pixel classes."""
        if cloud.colors is not None:
            self._colors = Column(
                self._group,
                "colors",
                np.uint8,
                (3,),
                chunk_rows=POINTS_PER_CHUNK,
                flush_rows=POINTS_PER_CHUNK,
                **self._compression,
            )
        width, height = self.view.resolution
        for name, given, dtype in (
            ("visibility", cloud.visibility, np.bool_),
            ("pixel_class", cloud.pixel_class, np.uint8),
        ):
            if given is None:
                continue
            column = Column(
                self._group,
                name,
                dtype,
                (height, width),
                chunk_rows=1,
                flush_rows=1,
                initial_rows=frame_index,
                **self._compression,
            )
            if name == "visibility":
                self._visibility = column
            else:
                self._pixel_class = column

    def finish(self) -> None:
        columns = (self._points, self._offsets, self._present, self._colors, self._visibility, self._pixel_class)
        for column in columns:
            if column is not None:
                column.flush()


class TruthColumns:
    """vertices/present of one session's truth (format 1.1): one frame per chunk, deflate like the clouds."""

    def __init__(self, session: h5py.Group, source: str, vertices: int, compression_level: int) -> None:
        group = session.create_group("truth")
        group.attrs["source"] = source
        self._shape = (vertices, 3)
        self._vertices = Column(
            group, "vertices", np.float32, self._shape, chunk_rows=1, flush_rows=1, **deflate(compression_level)
        )
        self._present = Column(group, "present", np.bool_)

    @property
    def columns(self) -> tuple[Column, ...]:
        return (self._vertices, self._present)

    def append(self, vertices: npt.NDArray[np.float32] | None) -> None:
        """One frame's truth; None where it is held out (stored as zeros, ``present`` false)."""
        self._vertices.append((np.zeros(self._shape, np.float32) if vertices is None else vertices)[np.newaxis])
        self._present.append(np.array([vertices is not None]))


class PoseColumns:
    """matrix/valid/reprojection_error_px/tags_seen of one session's body pose."""

    def __init__(self, session: h5py.Group, source: str) -> None:
        group = session.create_group("pose")
        group.attrs["source"] = source
        self._matrix = Column(group, "matrix", np.float64, (4, 4), chunk_rows=1024)
        self._valid = Column(group, "valid", np.bool_)
        self._error = Column(group, "reprojection_error_px", np.float32)
        self._tags = Column(group, "tags_seen", STRING)

    @property
    def columns(self) -> tuple[Column, ...]:
        return (self._matrix, self._valid, self._error, self._tags)

    def append(self, pose: BodyPose) -> None:
        """An invalid pose is stored as the identity, flagged invalid."""
        matrix = np.asarray(pose.matrix, dtype=np.float64) if pose.valid else np.eye(4)
        self._matrix.append(matrix[np.newaxis])
        self._valid.append(np.array([pose.valid]))
        self._error.append(np.array([pose.reprojection_error_px], dtype=np.float32))
        self._tags.append([",".join(str(tag) for tag in pose.tags_seen)])
