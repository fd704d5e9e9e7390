"""Hidden test labels (``labels.h5``) and the dataset the scorer sees when they are kept apart.

``softprop-data export-public`` splits a dataset in two: ``public.h5``, a valid softprop file whose
hidden frames keep their images but have no clouds, and ``labels.h5``, which holds those clouds
(points, colours, visibility masks) with the full dataset's fingerprint. ``open_scored_dataset``
joins them again, so that scoring ``public.h5`` plus ``labels.h5`` reads exactly the clouds, the
occlusion masks and the fingerprint of the full file.

``labels.h5`` (root attributes ``schema`` = "softprop-labels", ``schema_version``,
``dataset_name``, ``dataset_fingerprint``, ``public_fingerprint``, ``split_name``,
``split_sha256``, ``part``): ``/frame_uid`` (N,) UTF-8, and per view ``/views/<view>/points``
(P, 3) float32 mm in the body frame, ``offsets`` (N+1,) int64, ``present`` (N,) bool and,
where the view has them, ``colors`` (P, 3) uint8 and ``visibility`` (N, Hd, Wd) bool.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.format.hdf5 import attribute_text, open_hdf5
from softprop_data.format.public import PUBLIC_OF_ATTRIBUTE
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.format.writer import HDF5_LIBVER
from softprop_data.records.dataset import ExternalView, ViewCloud
from softprop_data.scoring.errors import LabelsError

__all__ = ["LabelledDataset", "Labels", "LabelsError", "LabelsHeader", "open_scored_dataset", "write_labels"]

LABELS_SCHEMA = "softprop-labels"
LABELS_VERSION = "1.0.0"
_HEADER_FIELDS = ("dataset_name", "dataset_fingerprint", "public_fingerprint", "split_name", "split_sha256", "part")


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
    frames: Iterable[tuple[str, Mapping[str, ViewCloud]]],
) -> None:
    """Write ``labels.h5`` at ``path`` (the caller renames it into place): hidden frames' clouds per view."""
    uids: list[str] = []
    clouds: dict[str, list[ViewCloud | None]] = {view: [] for view in views}
    for uid, frame_clouds in frames:
        uids.append(uid)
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
    if present and present[0].visibility is not None:
        width, height = view.resolution
        blank = np.zeros((height, width), np.bool_)
        masks = [blank if cloud is None or cloud.visibility is None else cloud.visibility for cloud in column]
        group.create_dataset("visibility", data=np.stack(masks), compression="gzip")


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
        if version.split(".")[0] != LABELS_VERSION.split(".")[0]:
            raise LabelsError(f"{where}: labels version {version!r} is not {LABELS_VERSION}; upgrade softprop-data")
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

    def view_cloud(self, view: str, uid: str) -> ViewCloud | None:
        """The hidden cloud of ``view`` in frame ``uid`` (which must be labelled), or None if absent."""
        row = self.row_of[uid]
        group = self._file[f"views/{view}"]
        if not bool(group["present"][row]):
            return None
        rows = slice(int(self._offsets[view][row]), int(self._offsets[view][row + 1]))
        points = np.asarray(group["points"][rows])
        if not np.all(np.isfinite(points)):
            raise LabelsError(
                f"{self.path}: /views/{view}/points: frame {uid} holds NaN or infinite ground-truth points; "
                "export the labels again"
            )
        return ViewCloud(
            points=points,
            colors=np.asarray(group["colors"][rows]) if "colors" in group else None,
            visibility=np.asarray(group["visibility"][row]) if "visibility" in group else None,
        )

    def close(self) -> None:
        self._file.close()


class LabelledDataset(SoftPropDataset):
    """A public file with its hidden labels put back: the clouds and fingerprint of the full dataset."""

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
