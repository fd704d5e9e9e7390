"""Hidden test labels (``labels.h5``) and the dataset the scorer sees when they are kept apart.

``softprop-data export-public`` splits a dataset in two: ``public.h5``, a valid softprop file whose
hidden frames keep their images but have no clouds (and, format 1.1, held-out truth), and
``labels.h5``, which holds those clouds (points, colours, visibility masks, pixel classes) and
truth, with the full dataset's fingerprint. ``open_scored_dataset`` joins them again, so that
scoring ``public.h5`` plus ``labels.h5`` reads exactly the clouds, masks, truth and fingerprint of
the full file.

``labels.h5`` (root attributes ``schema`` = "softprop-labels", ``schema_version`` 1.1.0 (1.0.0
labels, without truth and pixel classes, are still read), ``dataset_name``, ``dataset_fingerprint``,
``public_fingerprint``, ``split_name``, ``split_sha256``, ``part``): ``/frame_uid`` (N,) UTF-8, and
per view ``/views/<view>/points`` (P, 3) float32 mm in the body frame, ``offsets`` (N+1,) int64,
``present`` (N,) bool and, where the view has them, ``colors`` (P, 3) uint8, ``visibility``
(N, Hd, Wd) bool and ``pixel_class`` (N, Hd, Wd) uint8 (1.1). Where only some rows' frames have a
mask in the full file, ``has_visibility`` / ``has_pixel_class`` (N,) bool say which. Where the
dataset has truth (1.1): ``/truth/vertices`` (N, R, 3) float32 mm and ``/truth/present`` (N,) bool
(false, with zero vertices, for frames whose session has no truth or whose truth is not in the file).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.format.hdf5 import attribute_text, open_hdf5
from softprop_data.format.public import PUBLIC_OF_ATTRIBUTE
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.format.safety import check_rows
from softprop_data.format.writer import HDF5_LIBVER
from softprop_data.records.dataset import ExternalView, PixelClass, ViewCloud
from softprop_data.scoring.errors import LabelsError

__all__ = [
    "LabelledDataset",
    "LabelledFrame",
    "Labels",
    "LabelsError",
    "LabelsHeader",
    "open_scored_dataset",
    "write_labels",
]

LABELS_SCHEMA = "softprop-labels"
LABELS_VERSION = "1.1.0"
_HEADER_FIELDS = ("dataset_name", "dataset_fingerprint", "public_fingerprint", "split_name", "split_sha256", "part")
_MASKS = {"visibility": np.dtype(np.bool_), "pixel_class": np.dtype(np.uint8)}

FloatArray = npt.NDArray[np.float32]
LabelledFrame = tuple[str, Mapping[str, ViewCloud], FloatArray | None]
"""One hidden frame: its uid, its clouds per view, and its truth (R, 3) or None."""


@dataclass(frozen=True)
class LabelsHeader:
    dataset_name: str
    dataset_fingerprint: str  # the full dataset's: what split manifests and submissions cite
    public_fingerprint: str  # the public file's own, so labels never pair with another public file
    split_name: str
    split_sha256: str
    part: str


def write_labels(
    path: Path,
    header: LabelsHeader,
    views: Mapping[str, ExternalView],
    frames: Iterable[LabelledFrame],
    *,
    truth_vertices: int | None = None,
) -> None:
    """Write ``labels.h5`` at ``path`` (the caller renames it into place): hidden frames' clouds per view.

    ``truth_vertices`` (R) where the dataset has truth: ``/truth`` is written, a row per frame.
    """
    uids: list[str] = []
    clouds: dict[str, list[ViewCloud | None]] = {view: [] for view in views}
    truths: list[FloatArray | None] = []
    for uid, frame_clouds, truth in frames:
        uids.append(uid)
        truths.append(truth)
        for view in views:
            clouds[view].append(frame_clouds.get(view))
    with h5py.File(path, "w", libver=HDF5_LIBVER) as file:
        file.attrs["schema"] = LABELS_SCHEMA
        file.attrs["schema_version"] = LABELS_VERSION
        for name in _HEADER_FIELDS:
            file.attrs[name] = getattr(header, name)
        file.create_dataset("frame_uid", data=np.array(uids, dtype=h5py.string_dtype("utf-8")))
        for view, column in clouds.items():
            _write_view(file.create_group(f"views/{view}"), views[view], column)
        if truth_vertices is not None:
            blank = np.zeros((truth_vertices, 3), np.float32)
            stacked = np.stack([blank if truth is None else truth for truth in truths]) if truths else blank[:0][None]
            group = file.create_group("truth")
            group.create_dataset("vertices", data=stacked.reshape(len(truths), truth_vertices, 3), compression="gzip")
            group.create_dataset("present", data=np.array([truth is not None for truth in truths], dtype=np.bool_))


def _write_view(group: h5py.Group, view: ExternalView, column: list[ViewCloud | None]) -> None:
    present = [cloud for cloud in column if cloud is not None]
    points = [cloud.points for cloud in present]
    offsets = np.concatenate([[0], np.cumsum([len(cloud.points) if cloud else 0 for cloud in column])])
    group.create_dataset(
        "points", data=np.concatenate(points) if points else np.zeros((0, 3), np.float32), compression="gzip"
    )
    group.create_dataset("offsets", data=offsets.astype(np.int64))
    group.create_dataset("present", data=np.array([cloud is not None for cloud in column], dtype=np.bool_))
    if present and present[0].colors is not None:
        group.create_dataset("colors", data=np.concatenate([cloud.colors for cloud in present]), compression="gzip")
    width, height = view.resolution
    for name, dtype in _MASKS.items():
        given = [None if cloud is None else getattr(cloud, name) for cloud in column]
        if all(mask is None for mask in given):
            continue
        blank = np.zeros((height, width), dtype)
        group.create_dataset(
            name, data=np.stack([blank if mask is None else mask for mask in given]), compression="gzip"
        )
        wanted = [cloud is None or getattr(cloud, name) is not None for cloud in column]
        if not all(wanted):  # some frames' views have no such mask in the full file
            group.create_dataset(f"has_{name}", data=np.array(wanted, dtype=np.bool_))


class Labels:
    """A read-only ``labels.h5``, checked on open. Use ``Labels.open(path)``."""

    def __init__(self, path: Path, file: h5py.File) -> None:
        self.path = path
        self._file = file
        where = str(path)
        if attribute_text(file.attrs.get("schema", "")) != LABELS_SCHEMA:
            raise LabelsError(
                f"{where}: /@schema is not '{LABELS_SCHEMA}'; make labels with softprop-data export-public"
            )
        version = attribute_text(file.attrs.get("schema_version", ""))
        known = LABELS_VERSION.split(".")[:2]
        parts = version.split(".")
        if len(parts) != 3 or parts[0] != known[0] or not parts[1].isdigit() or int(parts[1]) > int(known[1]):
            raise LabelsError(
                f"{where}: labels version {version!r} is not 1.0 or {LABELS_VERSION}; upgrade softprop-data"
            )
        missing = [name for name in _HEADER_FIELDS if name not in file.attrs]
        if missing:
            raise LabelsError(f"{where}: root attributes {missing} are missing; export the labels again")
        wrong = [name for name in _HEADER_FIELDS if not isinstance(file.attrs[name], str | bytes)]
        if wrong:
            raise LabelsError(f"{where}: root attribute /@{wrong[0]} is not a string; export the labels again")
        self.header = LabelsHeader(**{name: attribute_text(file.attrs[name]) for name in _HEADER_FIELDS})
        uids = file.get("frame_uid")
        if not isinstance(uids, h5py.Dataset) or h5py.check_string_dtype(uids.dtype) is None:
            raise LabelsError(f"{where}: /frame_uid must be a 1-D UTF-8 string dataset; export the labels again")
        self.row_of = {str(uid): row for row, uid in enumerate(uids.asstr()[()])}
        self._offsets = {view: self._view_offsets(str(view)) for view in file.get("views", {})}

    def _view_offsets(self, view: str) -> npt.NDArray[np.int64]:
        group = self._file[f"views/{view}"]
        if not {"points", "offsets", "present"} <= set(group):
            raise LabelsError(f"{self.path}: /views/{view} needs points, offsets and present; export the labels again")
        offsets = np.asarray(group["offsets"][()], dtype=np.int64)
        if offsets.shape != (len(self.row_of) + 1,) or offsets[-1] != group["points"].shape[0]:
            raise LabelsError(
                f"{self.path}: /views/{view}/offsets does not match /frame_uid and points; export the labels again"
            )
        return offsets

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Labels:
        resolved = Path(path)
        file = open_hdf5(resolved)
        try:
            return cls(resolved, file)
        except BaseException:
            file.close()
            raise

    @property
    def views(self) -> list[str]:
        return list(self._offsets)

    def check(self, views: Mapping[str, ExternalView], rest_vertices: int | None) -> None:
        """Refuse masks not of each view's resolution, and truth not of the dataset's rest shape, before reading."""
        rows = len(self.row_of)
        for view in self.views:
            group = self._file[f"views/{view}"]
            width, height = views[view].resolution
            for name, dtype in _MASKS.items():
                found = group.get(name)
                if found is not None and (found.shape != (rows, height, width) or found.dtype != dtype):
                    raise LabelsError(
                        f"{self.path}: /views/{view}/{name} is a mask of the wrong shape: {found.dtype} {found.shape},"
                        f" not ({rows}, {height}, {width}) {dtype.name}; export the labels again"
                    )
                flags = group.get(f"has_{name}")
                if flags is not None and (flags.shape != (rows,) or flags.dtype != np.bool_):
                    raise LabelsError(f"{self.path}: /views/{view}/has_{name} is not ({rows},) bool; export again")
        truth = self._file.get("truth")
        if truth is None:
            return
        vertices, present = truth.get("vertices"), truth.get("present")
        if rest_vertices is None or vertices is None or vertices.shape != (rows, rest_vertices, 3):
            raise LabelsError(
                f"{self.path}: /truth/vertices is not ({rows}, R, 3) float with R the public file's rest-shape "
                "vertices; export the labels again"
            )
        if present is None or present.shape != (rows,) or present.dtype != np.bool_:
            raise LabelsError(f"{self.path}: /truth/present is not ({rows},) bool; export the labels again")

    def view_cloud(self, view: str, uid: str) -> ViewCloud | None:
        """The hidden cloud of ``view`` in frame ``uid`` (which must be labelled), or None if absent."""
        return self.view_clouds(view, [self.row_of[uid]], colors=True)[0]

    def view_clouds(self, view: str, rows: Sequence[int], *, colors: bool) -> list[ViewCloud | None]:
        """The hidden clouds of ``view`` in labels rows ``rows`` (increasing): one read of their span per member."""
        group = self._file[f"views/{view}"]
        if not rows:
            return []
        if any(later <= earlier for earlier, later in itertools.pairwise(rows)):
            return [self.view_clouds(view, [row], colors=colors)[0] for row in rows]
        first, last = rows[0], rows[-1] + 1
        offsets = self._offsets[view]
        present = np.asarray(group["present"][first:last])
        start, stop = int(offsets[first]), int(offsets[last])
        check_rows(group["points"], stop - start, str(self.path), LabelsError)
        points = np.asarray(group["points"][start:stop])
        point_colors = np.asarray(group["colors"][start:stop]) if colors and "colors" in group else None
        masks = {name: self._masks(group, name, first, last) for name in _MASKS}
        flags = {name: self._flags(group, name, first, last) for name in _MASKS}
        clouds: list[ViewCloud | None] = []
        for row in rows:
            position = row - first
            if not present[position]:
                clouds.append(None)
                continue
            own = slice(int(offsets[row]) - start, int(offsets[row + 1]) - start)
            if not np.all(np.isfinite(points[own])):
                uid = next(uid for uid, number in self.row_of.items() if number == row)
                raise LabelsError(
                    f"{self.path}: /views/{view}/points: frame {uid} holds NaN or infinite ground-truth points; "
                    "export the labels again"
                )
            read: dict[str, npt.NDArray[Any] | None] = {}
            for name, stored in masks.items():
                read[name] = None if stored is None or not flags[name][position] else stored[position]
            classes, visible = read["pixel_class"], read["visibility"]
            clouds.append(
                ViewCloud(
                    points=points[own],
                    colors=None if point_colors is None else point_colors[own],
                    visibility=visible if visible is not None or classes is None else classes == PixelClass.BODY,
                    pixel_class=classes,
                )
            )
        return clouds

    def _masks(self, group: h5py.Group, name: str, first: int, last: int) -> npt.NDArray[Any] | None:
        if name not in group:
            return None
        check_rows(group[name], last - first, str(self.path), LabelsError)
        values = np.asarray(group[name][first:last])
        if name == "pixel_class" and values.size and int(values.max()) > max(PixelClass):
            raise LabelsError(
                f"{self.path}: /views/{group.name.rsplit('/', 1)[1]}/pixel_class holds {int(values.max())}; "
                "classes are 0..3, export the labels again"
            )
        return values

    def _flags(self, group: h5py.Group, name: str, first: int, last: int) -> npt.NDArray[np.bool_]:
        flags = group.get(f"has_{name}")
        return np.ones(last - first, np.bool_) if flags is None else np.asarray(flags[first:last])

    def truth_rows(self, rows: Sequence[int]) -> tuple[FloatArray, npt.NDArray[np.bool_]] | None:
        """The truth of labels rows ``rows`` (increasing): vertices (n, R, 3) and present (n,), or None (no truth)."""
        truth = self._file.get("truth")
        if truth is None or not rows:
            return None
        if any(later <= earlier for earlier, later in itertools.pairwise(rows)):
            parts = [self.truth_rows([row]) for row in rows]
            return (
                np.concatenate([part[0] for part in parts if part is not None]),
                np.concatenate([part[1] for part in parts if part is not None]),
            )
        first, last = rows[0], rows[-1] + 1
        check_rows(truth["vertices"], last - first, str(self.path), LabelsError)
        picked = np.asarray(rows) - first
        vertices = np.asarray(truth["vertices"][first:last], dtype=np.float32)[picked]
        if not np.all(np.isfinite(vertices)):
            raise LabelsError(f"{self.path}: /truth/vertices holds NaN or infinite values; export the labels again")
        return vertices, np.asarray(truth["present"][first:last])[picked]

    def close(self) -> None:
        self._file.close()


class LabelledDataset(SoftPropDataset):
    """A public file with its hidden labels put back: the clouds, masks, truth and fingerprint of the full dataset."""

    def __init__(self, path: Path, file: h5py.File, labels: Labels) -> None:
        super().__init__(path, file)
        self.labels = labels
        own = attribute_text(file.attrs.get("fingerprint", ""))
        if labels.header.public_fingerprint != own:
            raise LabelsError(
                f"{labels.path}: exported with public file {labels.header.public_fingerprint[:12]}…, not {path} "
                f"({own[:12]}…); give the labels.h5 written together with this public file"
            )
        if sorted(labels.views) != sorted(self.views):
            raise LabelsError(f"{labels.path}: labels views {labels.views} are not {path}'s {list(self.views)}")
        unknown = sorted(set(labels.row_of) - set(self.frame_uids()))
        if unknown:
            raise LabelsError(f"{labels.path}: frame {unknown[0]} is not in {path} ({len(unknown)} such)")
        rest = self.body.rest_shape
        labels.check(self.views, None if rest is None else len(rest))
        self._refuse_hidden_truth()

    def _refuse_hidden_truth(self) -> None:
        """A public file must not carry the truth of the frames its labels hold (``truth/present`` false there)."""
        uids = self.frame_uids()
        for session in self.sessions:
            node = self.file.get(f"sessions/{session}/truth/present")
            frames = self.session_frame_count(session)
            if not isinstance(node, h5py.Dataset) or node.shape != (frames,) or node.dtype != np.bool_:
                continue  # no truth, or a damaged member the reader refuses when it is read
            present = np.asarray(node[()], dtype=np.bool_)
            first = self.session_range(session).start
            for local in np.flatnonzero(present).tolist():
                uid = uids[first + local]
                if uid in self.labels.row_of:
                    raise LabelsError(
                        f"{self.path}: /sessions/{session}/truth/present[{local}] is true for hidden frame {uid}: "
                        "a public file must not carry the hidden frames' truth; export it again with "
                        "softprop-data export-public"
                    )

    def _hidden(self, session_id: str, start: int, stop: int) -> tuple[list[int], list[int]]:
        """Of frames ``start:stop`` of a session, the positions that are labelled and their labels rows."""
        first = self.session_range(session_id).start
        uids = self.frame_uids()[first + start : first + stop]
        pairs = [(position, self.labels.row_of[uid]) for position, uid in enumerate(uids) if uid in self.labels.row_of]
        return [position for position, _ in pairs], [row for _, row in pairs]

    @property
    def fingerprint(self) -> str:
        return self.labels.header.dataset_fingerprint

    @property
    def name(self) -> str:
        return self.labels.header.dataset_name

    def view_cloud(self, view: str, index: int) -> ViewCloud | None:
        uid = self.frame_ref(index).uid
        if uid not in self.labels.row_of:
            return super().view_cloud(view, index)
        if view not in self.views:
            raise KeyError(f"{self.path}: no view {view!r}; views are {list(self.views)}")
        return self.labels.view_cloud(view, uid)

    def view_clouds(
        self, view: str, session_id: str, start: int, stop: int, *, colors: bool = False
    ) -> list[ViewCloud | None]:
        clouds = super().view_clouds(view, session_id, start, stop, colors=colors)
        positions, rows = self._hidden(session_id, start, stop)
        for position, cloud in zip(positions, self.labels.view_clouds(view, rows, colors=colors), strict=True):
            clouds[position] = cloud
        return clouds

    def truth_block(self, session_id: str, start: int, stop: int) -> tuple[FloatArray, npt.NDArray[np.bool_]] | None:
        block = super().truth_block(session_id, start, stop)
        positions, rows = self._hidden(session_id, start, stop)
        hidden = self.labels.truth_rows(rows)
        if block is None or hidden is None:
            return block
        vertices, present = block[0].copy(), block[1].copy()
        vertices[positions], present[positions] = hidden
        return vertices, present

    def truth(self, index: int) -> FloatArray | None:
        ref = self.frame_ref(index)
        block = self.truth_block(ref.session, ref.local_index, ref.local_index + 1)
        return None if block is None or not bool(block[1][0]) else block[0][0]

    def cloud(self, view: str, index: int) -> npt.NDArray[np.float32] | None:
        found = self.view_cloud(view, index)
        return None if found is None else found.points

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.labels.close()


def open_scored_dataset(
    dataset_path: str | os.PathLike[str], labels_path: str | os.PathLike[str] | None = None
) -> SoftPropDataset:
    """The dataset to score against: the full file, or a public file joined with its ``labels.h5``."""
    if labels_path is None:
        dataset = open_dataset(dataset_path)
        if PUBLIC_OF_ATTRIBUTE in dataset.file.attrs:
            dataset.close()
            raise LabelsError(
                f"{dataset_path}: a public file, whose hidden frames have no clouds; score it with its labels.h5 "
                "(--labels)"
            )
        return dataset
    labels = Labels.open(labels_path)
    try:
        resolved = Path(dataset_path)
        file = open_hdf5(resolved)
    except BaseException:
        labels.close()
        raise
    try:
        return LabelledDataset(resolved, file, labels)
    except BaseException:
        file.close()
        labels.close()
        raise
