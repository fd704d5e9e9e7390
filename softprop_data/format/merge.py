"""One dataset from several one-session shard files: their sessions copied as stored, the root re-hashed.

``merge_shards`` copies the first shard beside the destination, copies every later shard's
session groups into it (an HDF5 object copy: stored chunks as they are, so encoded images keep
their bytes), sets the normalization and the source hash it is given, re-hashes the content into
the fingerprint, sets ``complete`` last and renames the file onto the destination. The shards
must share their header (body, cameras, views); the caller checks their calibrations agree.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data._atomic import refuse_existing, temporary_sibling
from softprop_data.errors import ConversionError
from softprop_data.format.columns import STRING
from softprop_data.format.fingerprint import fingerprint_of_file
from softprop_data.format.hdf5 import attribute_list
from softprop_data.format.writer import HDF5_LIBVER
from softprop_data.records.dataset import Normalization

__all__ = ["PointBounds", "merge_shards", "stored_bounds"]

_BLOCK_ROWS = 1 << 20


class PointBounds(NamedTuple):
    """The bounding box (mm) of a dataset's stored points."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]


def stored_bounds(path: str | os.PathLike[str]) -> PointBounds | None:
    """The bounding box of every finite stored point of every session and view; None where there is none."""
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    with h5py.File(path, "r") as file:
        for session in file["sessions"].values():
            for view in session["clouds"].values():
                points = view["points"]
                for start in range(0, points.shape[0], _BLOCK_ROWS):
                    block = np.asarray(points[start : start + _BLOCK_ROWS], dtype=np.float64)
                    block = block[np.all(np.isfinite(block), axis=1)]
                    if len(block):
                        low, high = np.minimum(low, block.min(axis=0)), np.maximum(high, block.max(axis=0))
    if not np.all(np.isfinite(low)):
        return None
    return PointBounds(_triple(low), _triple(high))


def merge_shards(
    shards: Sequence[str | os.PathLike[str]],
    destination: str | os.PathLike[str],
    *,
    source_sha256: str,
    normalization: Normalization | None = None,
    overwrite: bool = False,
) -> str:
    """Write the sessions of ``shards``, in order, as one dataset at ``destination``; return its fingerprint.

    ``normalization`` replaces the first shard's where given. The file is written beside the
    destination and renamed when complete; an existing destination is refused unless ``overwrite``.
    """
    target = Path(destination)
    refuse_existing(target, overwrite)
    temporary = temporary_sibling(target)
    try:
        shutil.copyfile(shards[0], temporary)
        with h5py.File(temporary, "r+", libver=HDF5_LIBVER) as file:
            file.attrs["complete"] = False
            order = _copy_sessions(file, shards[1:])
            if normalization is not None:
                file["normalization/center"][...] = np.asarray(normalization.center, dtype=np.float64)
                file["normalization/scale"][()] = float(normalization.scale)
            file.attrs["source_sha256"] = source_sha256
            cameras = attribute_list(file["cameras/internal"].attrs["order"])
            views = attribute_list(file["cameras/external"].attrs["order"])
            fingerprint = fingerprint_of_file(file, cameras, views, order)
            file.attrs["fingerprint"] = fingerprint
            file.flush()
            file.attrs["complete"] = True
        with open(temporary, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise ConversionError(
            f"{target}: the merged dataset could not be written beside it ({error}); free space or choose "
            "another path, then rerun"
        ) from error
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return fingerprint


def _copy_sessions(file: h5py.File, shards: Sequence[str | os.PathLike[str]]) -> list[str]:
    """Copy every session of ``shards`` into ``file`` after its own; the session order."""
    order = attribute_list(file["sessions"].attrs["order"])
    for shard in shards:
        with h5py.File(shard, "r") as source:
            for session in attribute_list(source["sessions"].attrs["order"]):
                source.copy(source[f"sessions/{session}"], file["sessions"], name=session)
                order.append(session)
    file["sessions"].attrs["order"] = np.array(order, dtype=STRING)
    return order


def _triple(values: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    return float(values[0]), float(values[1]), float(values[2])
