"""The submission format (``schemas/submission-1.1.json``): predicted clouds per frame and view.

An HDF5 file: root attributes ``schema`` = "softprop-submission", ``schema_version``, ``method``,
``dataset_fingerprint``, ``split_sha256`` (and optionally ``description``,
``runtime_ms_per_frame``, ``hardware``, ``training_split_sha256``, the sha256 of the split the
model trained on, and, version 1.1, ``training_identity``, that split's training identity
(``softprop_data.splits.training_identity``), which the leaderboard compares with its board's: a
submission with it is accepted on every board of that identity, one with only
``training_split_sha256`` on its own split's board); ``/frame_uid`` (N,) UTF-8; and per view
``/views/<view>/points`` (P, 3) float32 mm in the body frame with ``/views/<view>/offsets``
(N+1,) int64. The view ``all`` is one prediction scored against every present view.

Submissions are untrusted: ``open_submission`` looks at every link before touching any data
and refuses external links, soft links, virtual datasets and external storage, so nothing
outside the file is ever opened; deep nesting, absurd shapes and compression bombs are refused
too (``softprop_data.format.safety``), and sizes are checked against limits before anything is read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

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
SUBMISSION_VERSION = "1.1.0"  # 1.1: training_identity; a submission without it is written as 1.0.0, as before
SUBMISSION_VERSION_PLAIN = "1.0.0"
ALL_VIEWS = "all"
MAX_POINTS = 200_000_000  # 2.4 GB of float32 xyz: far beyond any benchmark split
MAX_FRAMES = 10_000_000
_HEX64 = re.compile(r"[0-9a-f]{64}")

Default = TypeVar("Default", str, None)


@dataclass(frozen=True)
class SubmissionInfo:
    method: str
    dataset_fingerprint: str
    split_sha256: str
    description: str = ""
    runtime_ms_per_frame: float | None = None
    hardware: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)
    training_split_sha256: str | None = None  # the split a trained model learnt from; None: not recorded
    training_identity: str | None = None  # that split's training identity (1.1); None: not recorded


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
                identity = self.info.training_identity
                file.attrs["schema_version"] = SUBMISSION_VERSION if identity is not None else SUBMISSION_VERSION_PLAIN
                file.attrs["method"] = self.info.method
                file.attrs["dataset_fingerprint"] = self.info.dataset_fingerprint
                file.attrs["split_sha256"] = self.info.split_sha256
                file.attrs["description"] = self.info.description
                file.attrs["hardware"] = self.info.hardware
                if self.info.runtime_ms_per_frame is not None:
                    file.attrs["runtime_ms_per_frame"] = float(self.info.runtime_ms_per_frame)
                if self.info.training_split_sha256 is not None:
                    file.attrs["training_split_sha256"] = self.info.training_split_sha256
                if identity is not None:
                    file.attrs["training_identity"] = identity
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


def _text(file: h5py.File, name: str, where: str, default: Default) -> str | Default:
    """The string root attribute ``name``, or ``default`` when absent; another type (an array, a number) is refused."""
    if name not in file.attrs:
        return default
    value = file.attrs[name]
    if not isinstance(value, str | bytes):
        kind = f"an array of {value.dtype}" if isinstance(value, np.ndarray) else f"a {type(value).__name__}"
        raise SubmissionError(f"{where}: /@{name} is {kind}, not a string; write it with SubmissionWriter")
    try:
        return attribute_text(value)
    except UnicodeDecodeError:
        raise SubmissionError(f"{where}: /@{name} is not UTF-8 text; write it with SubmissionWriter") from None


def _identity(file: h5py.File, where: str) -> str | None:
    """``training_identity`` (1.1): absent, or 64 lowercase hex digits (it is printed in refusals: no other text)."""
    value = _text(file, "training_identity", where, None)
    if value is not None and not _HEX64.fullmatch(value):
        raise SubmissionError(
            f"{where}: /@training_identity is not 64 lowercase hex digits (a sha256); write it with SubmissionWriter"
        )
    return value


def _runtime(file: h5py.File, where: str) -> float | None:
    """``runtime_ms_per_frame``: absent, or one number (NaN allowed: the time was not measured)."""
    value = file.attrs.get("runtime_ms_per_frame")
    if value is None:
        return None
    array = np.asarray(value)
    if array.shape != () or array.dtype.kind not in "fiu":
        raise SubmissionError(
            f"{where}: /@runtime_ms_per_frame is {array.dtype} {array.shape}, not one number; write it again"
        )
    return float(array)


class SubmissionReader:
    """A validated-on-open, read-only submission. Use ``open_submission``."""

    def __init__(self, path: Path, file: h5py.File) -> None:
        self.path = path
        self._file = file
        where = str(path)
        if _text(file, "schema", where, "") != SUBMISSION_SCHEMA:
            raise SubmissionError(f"{where}: /@schema is not '{SUBMISSION_SCHEMA}'; write it with SubmissionWriter")
        version = _text(file, "schema_version", where, "")
        if version.split(".")[0] != SUBMISSION_VERSION.split(".")[0]:
            raise SubmissionError(
                f"{where}: submission version {version!r} is not {SUBMISSION_VERSION}; upgrade softprop-data"
            )
        self.info = SubmissionInfo(
            method=_text(file, "method", where, ""),
            dataset_fingerprint=_text(file, "dataset_fingerprint", where, ""),
            split_sha256=_text(file, "split_sha256", where, ""),
            description=_text(file, "description", where, ""),
            runtime_ms_per_frame=_runtime(file, where),
            hardware=_text(file, "hardware", where, ""),
            training_split_sha256=_text(file, "training_split_sha256", where, None),
            training_identity=_identity(file, where),
        )
        if not self.info.method:
            raise SubmissionError(f"{where}: /@method is missing; name the method")
        self.frame_uids = self._uids(where)
        self.views = self._views(where)

    @property
    def training_split_sha256(self) -> str | None:
        """The sha256 of the split the model was trained on, or None where the submission does not say."""
        return self.info.training_split_sha256

    @property
    def training_identity(self) -> str | None:
        """The training identity of the split the model was trained on (1.1), or None where it does not say."""
        return self.info.training_identity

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

    def clouds(self, view: str, start: int, stop: int) -> list[npt.NDArray[np.float32]]:
        """The clouds of frames [start, stop) (positions in ``frame_uids``), from one read of their contiguous rows."""
        offsets = self.views[view]
        if not 0 <= start < stop <= len(self.frame_uids):
            raise SubmissionError(f"{self.path}: /views/{view}: no frames {start}..{stop} of {len(self.frame_uids)}")
        first, last = int(offsets[start]), int(offsets[stop])
        try:
            block = np.asarray(self._file[f"views/{view}/points"][first:last])
        except (OSError, RuntimeError, ValueError) as error:
            raise SubmissionError(
                f"{self.path}: /views/{view}: frames {self.frame_uids[start]}..{self.frame_uids[stop - 1]} cannot be "
                f"read ({str(error).split(chr(10))[0]}); the file is damaged, write it again"
            ) from error
        if not np.all(np.isfinite(block)):
            bad = int(np.searchsorted(offsets, first + int(np.argmax(~np.isfinite(block).all(axis=1))), "right")) - 1
            raise SubmissionError(f"{self.path}: /views/{view}: frame {self.frame_uids[bad]} holds NaN or Inf points")
        return [block[int(offsets[i]) - first : int(offsets[i + 1]) - first] for i in range(start, stop)]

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
