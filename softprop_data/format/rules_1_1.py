"""``validate``'s rules for the members format 1.1 added that the format document cannot express.

Per view, ``pixel_class`` holds PixelClass values (0..3) and is all 0 where the view is absent. Per
session, ``truth`` needs ``/body/rest_shape`` and ``/body/rest_faces`` (the mesh it deforms; the
document holds its vertex count to the rest shape's, the body checks the faces' indexes against
that), and a frame whose ``truth/present`` is false stores zero vertices. A public file
(``export-public``) carries no truth for its hidden frames (those without a cloud in any view). A
file that says it is 1.0.0 holds none of these members. Large members are read a block of frames
at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import h5py
import numpy as np

from softprop_data.errors import DatasetError
from softprop_data.format.public import PUBLIC_OF_ATTRIBUTE
from softprop_data.format.safety import MAX_READ_BYTES, read_whole
from softprop_data.records.dataset import PixelClass

__all__ = ["Rules11"]

Report = Callable[[str, str], None]


class Rules11:
    """Checks the format 1.1 members of one open file, reporting each problem found."""

    def __init__(self, where: str, report: Report, version: tuple[int, int, int]) -> None:
        self.where = where
        self.report = report
        self.version = version
        self.found: list[str] = []

    def _flags(self, node: Any, frames: int) -> np.ndarray[Any, Any] | None:
        if not isinstance(node, h5py.Dataset) or node.shape != (frames,) or node.dtype != np.bool_:
            return None
        return read_whole(node, self.where, DatasetError)

    def check_pixel_class(self, file: h5py.File, base: str) -> None:
        """``{base}/pixel_class``: classes 0..3, all 0 in the frames where the view is absent."""
        classes = file.get(f"{base}/pixel_class")
        if not isinstance(classes, h5py.Dataset):
            return
        self.found.append(classes.name)
        if classes.ndim != 3 or classes.dtype != np.uint8:
            return  # the document's checks reported it
        present = self._flags(file.get(f"{base}/present"), classes.shape[0])
        for start, block in _blocks(classes):
            per_frame = block.reshape(len(block), -1).max(axis=1, initial=0)
            high = np.flatnonzero(per_frame > max(PixelClass))
            if len(high):
                index = start + int(high[0])
                self.report(f"{base}/pixel_class[{index}]", f"holds {int(per_frame[high[0]])}; classes are 0..3")
                return
            if present is not None:
                marked = np.flatnonzero((per_frame > 0) & ~present[start : start + len(block)])
                if len(marked):
                    index = start + int(marked[0])
                    self.report(f"{base}/pixel_class[{index}]", "is not all 0 in a frame where the view is absent")
                    return

    def check_truth(self, file: h5py.File, base: str) -> None:
        """``{base}/truth``: the body's mesh exists, and held-out frames (present false) store zeros."""
        group = file.get(f"{base}/truth")
        if not isinstance(group, h5py.Group):
            return
        self.found.append(group.name)
        missing = [name for name in ("rest_shape", "rest_faces") if f"/body/{name}" not in file]
        if missing:
            wanted = " and ".join(f"/body/{name}" for name in missing)
            self.report(f"{base}/truth", f"needs {wanted}, the mesh whose vertices the truth deforms")
        vertices = group.get("vertices")
        if not isinstance(vertices, h5py.Dataset) or vertices.ndim != 3 or vertices.dtype.kind != "f":
            return
        present = self._flags(group.get("present"), vertices.shape[0])
        if present is not None and PUBLIC_OF_ATTRIBUTE in file.attrs:
            self._check_public(file, base, present)
        if present is None or present.all():
            return
        for start, block in _blocks(vertices, rows=np.flatnonzero(~present)):
            nonzero = np.flatnonzero(np.abs(block).reshape(len(block), -1).max(axis=1, initial=0) != 0)
            if len(nonzero):
                self.report(
                    f"{base}/truth/vertices[{start + int(nonzero[0])}]",
                    "holds vertices but truth/present is false there; held-out truth is stored as zeros",
                )
                return

    def _check_public(self, file: h5py.File, base: str, present: np.ndarray[Any, Any]) -> None:
        """A public file's hidden frames (no cloud in any view) carry no truth (``truth/present`` false)."""
        clouds = file.get(f"{base}/clouds")
        if not isinstance(clouds, h5py.Group):
            return
        seen = np.zeros(len(present), dtype=np.bool_)
        for view in clouds.values():
            flags = self._flags(view.get("present") if isinstance(view, h5py.Group) else None, len(present))
            if flags is None:
                return  # the document's checks reported it
            seen |= flags
        leaked = np.flatnonzero(present & ~seen)
        if len(leaked):
            self.report(
                f"{base}/truth/present[{int(leaked[0])}]",
                f"is true for a hidden frame of a public file ({len(leaked)} such): a public file must not carry "
                "the hidden frames' truth; export it again with softprop-data export-public",
            )

    def check_version(self) -> None:
        """A file that says it is older than 1.1 holds no 1.1 member."""
        if self.version[:2] < (1, 1) and self.found:
            self.report(
                "/@schema_version",
                f"is {'.'.join(map(str, self.version))} but the file holds format 1.1 members ({self.found[0]}); "
                "write it again with this softprop-data, which sets 1.1.0",
            )


def _blocks(dataset: h5py.Dataset, rows: np.ndarray[Any, Any] | None = None) -> Iterator[tuple[int, Any]]:
    """(first row, rows) blocks of ``dataset`` that each fit one bounded read; with ``rows``, only those rows."""
    frame_bytes = max(1, int(np.prod(dataset.shape[1:], dtype=np.int64)) * dataset.dtype.itemsize)
    step = max(1, MAX_READ_BYTES // 4 // frame_bytes)
    if rows is None:
        for start in range(0, int(dataset.shape[0]), step):
            yield start, np.asarray(dataset[start : start + step])
        return
    for index in rows.tolist():  # held-out frames: one chunk each
        yield int(index), np.asarray(dataset[int(index) : int(index) + 1])
