"""The submission format (``schemas/submission-1.0.json``): predicted clouds per frame and view.

An HDF5 file: root attributes ``schema`` = "softprop-submission", ``schema_version``, ``method``,
``dataset_fingerprint``, ``split_sha256`` (and optionally ``description``,
``runtime_ms_per_frame``, ``hardware``); ``/frame_uid`` (N,) UTF-8; and per view
``/views/<view>/points`` (P, 3) float32 mm in the body frame with ``/views/<view>/offsets``
(N+1,) int64. The view ``all`` is one prediction scored against every present view.

Submissions are untrusted: ``open_submission`` looks at every link before touching any data
and refuses external links, soft links, virtual datasets and external storage, so nothing
outside the file is ever opened; deep nesting, absurd shapes and compression bombs are refused
too (``softprop_data.format.safety``), and sizes are checked against limits before anything is read.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data._atomic import temporary_sibling
from softprop_data.format.hdf5 import attribute_text
from softprop_data.format.safety import check_rows, refuse_unsafe
from softprop_data.scoring.errors import SubmissionError

__all__ = [
    "SUBMISSION_SCHEMA",
    "SUBMISSION_VERSION",
    "SubmissionError",
    "SubmissionInfo",
    "SubmissionReader",
    "SubmissionWriter",
    "open_submission",
]

SUBMISSION_SCHEMA = "softprop-submission"
SUBMISSION_VERSION = "1.0.0"
ALL_VIEWS = "all"
MAX_POINTS = 200_000_000  # 2.4 GB of float32 xyz: far beyond any benchmark split
MAX_FRAMES = 10_000_000


@dataclass(frozen=True)
class SubmissionInfo:
    method: str
    dataset_fingerprint: str
    split_sha256: str
    description: str = ""
    runtime_ms_per_frame: float | None = None
    hardware: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)


class SubmissionWriter:
    """Writes a submission frame by frame, atomically: ``add(uid, {view: points})`` then close."""

    def __init__(self, path: str | os.PathLike[str], info: SubmissionInfo, views: Sequence[str]) -> None:
        self.path = Path(path)
        self.info = info
        self.views = list(views)
        if not self.views:
            raise SubmissionError(f"{self.path}: name at least one view (or 'all')")
        self._temporary = temporary_sibling(self.path)
        self._uids: list[str] = []
        self._points: dict[str, list[npt.NDArray[np.float32]]] = {view: [] for view in self.views}

    def add(self, frame_uid: str, clouds: Mapping[str, npt.ArrayLike]) -> None:
        if sorted(clouds) != sorted(self.views):
            raise SubmissionError(
                f"{self.path}: frame {frame_uid}: predictions for {sorted(clouds)}, expected {self.views}"
            )
        for view, points in clouds.items():
            array = np.asarray(points, dtype=np.float32)
            if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
                raise SubmissionError(f"{self.path}: frame {frame_uid}: view {view} points must be (N>0, 3) mm")
            self._points[view].append(array)
        self._uids.append(frame_uid)

    def __enter__(self) -> SubmissionWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()

    def close(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            with h5py.File(self._temporary, "w", libver=("earliest", "v110")) as file:
                file.attrs["schema"] = SUBMISSION_SCHEMA
                file.attrs["schema_version"] = SUBMISSION_VERSION
                file.attrs["method"] = self.info.method
                file.attrs["dataset_fingerprint"] = self.info.dataset_fingerprint
                file.attrs["split_sha256"] = self.info.split_sha256
                file.attrs["description"] = self.info.description
                file.attrs["hardware"] = self.info.hardware
                if self.info.runtime_ms_per_frame is not None:
                    file.attrs["runtime_ms_per_frame"] = float(self.info.runtime_ms_per_frame)
                file.create_dataset("frame_uid", data=np.array(self._uids, dtype=h5py.string_dtype("utf-8")))
                for view, clouds in self._points.items():
                    offsets = np.concatenate([[0], np.cumsum([len(cloud) for cloud in clouds])]).astype(np.int64)
                    points = np.concatenate(clouds) if clouds else np.zeros((0, 3), np.float32)
                    file.create_dataset(f"views/{view}/points", data=points, compression="gzip", shuffle=True)
                    file.create_dataset(f"views/{view}/offsets", data=offsets)
            os.replace(self._temporary, self.path)
        except BaseException:
            self._temporary.unlink(missing_ok=True)
            raise
        return self.path


class SubmissionReader:
    """A validated-on-open, read-only submission. Use ``open_submission``."""

    def __init__(self, path: Path, file: h5py.File) -> None:
        self.path = path
        self._file = file
        where = str(path)
        if attribute_text(file.attrs.get("schema", "")) != SUBMISSION_SCHEMA:
            raise SubmissionError(f"{where}: /@schema is not '{SUBMISSION_SCHEMA}'; write it with SubmissionWriter")
        version = attribute_text(file.attrs.get("schema_version", ""))
        if version.split(".")[0] != SUBMISSION_VERSION.split(".")[0]:
            raise SubmissionError(
                f"{where}: submission version {version!r} is not {SUBMISSION_VERSION}; upgrade softprop-data"
            )
        runtime = file.attrs.get("runtime_ms_per_frame")
        self.info = SubmissionInfo(
            method=attribute_text(file.attrs.get("method", "")),
            dataset_fingerprint=attribute_text(file.attrs.get("dataset_fingerprint", "")),
            split_sha256=attribute_text(file.attrs.get("split_sha256", "")),
            description=attribute_text(file.attrs.get("description", "")),
            runtime_ms_per_frame=None if runtime is None else float(runtime),
            hardware=attribute_text(file.attrs.get("hardware", "")),
        )
        if not self.info.method:
            raise SubmissionError(f"{where}: /@method is missing; name the method")
        self.frame_uids = self._uids(where)
        self.views = self._views(where)

    def _uids(self, where: str) -> list[str]:
        node = self._file.get("frame_uid")
        if not isinstance(node, h5py.Dataset) or h5py.check_string_dtype(node.dtype) is None or node.ndim != 1:
            raise SubmissionError(f"{where}: /frame_uid must be a 1-D UTF-8 string dataset")
        if node.shape[0] > MAX_FRAMES:
            raise SubmissionError(
                f"{where}: /frame_uid declares {node.shape[0]} frames, over the limit of {MAX_FRAMES}"
            )
        return [str(uid) for uid in node.asstr()[()]]

    def _views(self, where: str) -> dict[str, npt.NDArray[np.int64]]:
        group = self._file.get("views")
        if not isinstance(group, h5py.Group) or len(group) == 0:
            raise SubmissionError(f"{where}: /views holds no view; add /views/<view>/points and offsets")
        views = {}
        for view in group:
            points, offsets = group.get(f"{view}/points"), group.get(f"{view}/offsets")
            base = f"/views/{view}"
            if not isinstance(points, h5py.Dataset) or not isinstance(offsets, h5py.Dataset):
                raise SubmissionError(f"{where}: {base} needs points and offsets datasets")
            if points.dtype != np.float32 or points.ndim != 2 or points.shape[1] != 3:
                raise SubmissionError(
                    f"{where}: {base}/points is {points.dtype} {points.shape}; give (P, 3) float32 mm"
                )
            if points.shape[0] > MAX_POINTS:
                raise SubmissionError(
                    f"{where}: {base}/points declares {points.shape[0]} points, over the limit of {MAX_POINTS}"
                )
            if offsets.dtype != np.int64 or offsets.shape != (len(self.frame_uids) + 1,):
                raise SubmissionError(
                    f"{where}: {base}/offsets is {offsets.dtype} {offsets.shape}; "
                    f"give (N+1,) int64 with N = {len(self.frame_uids)}"
                )
            values = np.asarray(offsets[()])
            if values[0] != 0 or np.any(np.diff(values) < 0) or values[-1] != points.shape[0]:
                raise SubmissionError(
                    f"{where}: {base}/offsets must start at 0, never decrease and end at P = {points.shape[0]}"
                )
            check_rows(points, int(np.max(np.diff(values), initial=0)), where, SubmissionError)
            empty = np.flatnonzero(np.diff(values) == 0)
            if len(empty):
                raise SubmissionError(
                    f"{where}: {base}: frame {self.frame_uids[int(empty[0])]} has an empty cloud; "
                    "predict points for every frame"
                )
            views[str(view)] = values
        return views

    def cloud(self, view: str, index: int) -> npt.NDArray[np.float32]:
        offsets = self.views[view]
        try:
            points = np.asarray(self._file[f"views/{view}/points"][offsets[index] : offsets[index + 1]])
        except (OSError, RuntimeError, ValueError) as error:
            raise SubmissionError(
                f"{self.path}: /views/{view}: frame {self.frame_uids[index]} cannot be read "
                f"({str(error).split(chr(10))[0]}); the file is damaged, write it again"
            ) from error
        if not np.all(np.isfinite(points)):
            raise SubmissionError(f"{self.path}: /views/{view}: frame {self.frame_uids[index]} holds NaN or Inf points")
        return points

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> SubmissionReader:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()


def open_submission(path: str | os.PathLike[str]) -> SubmissionReader:
    """Open an untrusted submission read-only; refuse anything malformed or reaching outside the file."""
    resolved = Path(path)
    if not resolved.is_file():
        raise SubmissionError(f"{resolved}: no such submission file")
    if not h5py.is_hdf5(resolved):
        raise SubmissionError(
            f"{resolved}: not an HDF5 file; write submissions with softprop_data.scoring.SubmissionWriter"
        )
    try:
        file = h5py.File(resolved, "r", locking=False)
    except OSError as error:
        raise SubmissionError(f"{resolved}: cannot be read as HDF5 ({error}); the file is damaged") from error
    try:
        refuse_unsafe(file, str(resolved), SubmissionError)
        return SubmissionReader(resolved, file)
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as error:
        file.close()
        reason = str(error).split("\n")[0].split(" (")[0] or type(error).__name__
        raise SubmissionError(
            f"{resolved}: cannot be read ({type(error).__name__}: {reason}); the file is damaged, write it again"
        ) from error
    except BaseException:
        file.close()
        raise
