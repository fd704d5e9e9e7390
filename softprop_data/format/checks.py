"""Checks of stored values shared by the writer, the validator and the reader: rigid transforms, intrinsics,
positive sizes, dtypes, finiteness.

Each ``*_problem`` function says why a value is wrong (a phrase to follow its HDF5 path), or None.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

__all__ = [
    "RIGID_TOLERANCE",
    "all_finite",
    "dtype_matches",
    "finite_problem",
    "focal_problem",
    "intrinsics_problem",
    "positive_problem",
    "rigid_problem",
]

_BLOCK_ROWS = 1 << 20

RIGID_TOLERANCE = 1e-5
"""Largest allowed |R^T R - I| entry and |det R - 1| of a stored rotation."""


def rigid_problem(matrix: npt.NDArray[Any]) -> str | None:
    """Why ``matrix`` is not a rigid 4x4 transform, or None when it is one."""
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (4, 4):
        return f"has shape {matrix.shape}, expected (4, 4)"
    if not np.all(np.isfinite(matrix)):
        return "has non-finite entries"
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=RIGID_TOLERANCE):
        return f"has last row {matrix[3].tolist()}, expected [0, 0, 0, 1]"
    rotation = matrix[:3, :3]
    error = float(np.max(np.abs(rotation.T @ rotation - np.eye(3))))
    if error > RIGID_TOLERANCE:
        return f"has a rotation that is not orthonormal (max |R^T R - I| = {error:.2e})"
    determinant = float(np.linalg.det(rotation))
    if abs(determinant - 1.0) > RIGID_TOLERANCE:
        return f"has a rotation with determinant {determinant:.6f}, expected +1 (a reflection?)"
    return None


def finite_problem(values: npt.ArrayLike) -> str | None:
    """Why ``values`` are not all finite numbers, or None."""
    if not np.all(np.isfinite(np.asarray(values, dtype=np.float64))):
        return "holds NaN or infinite values"
    return None


def focal_problem(matrix: npt.NDArray[Any]) -> str | None:
    """Why a 3x3 pinhole matrix has no positive focal lengths or K[2, 2] != 1, or None."""
    if not (matrix[0, 0] > 0 and matrix[1, 1] > 0 and matrix[2, 2] == 1.0):
        return "must have positive focal lengths fx, fy and K[2, 2] = 1"
    return None


def intrinsics_problem(matrix: npt.ArrayLike) -> str | None:
    """Why ``matrix`` is not a usable 3x3 pinhole intrinsics matrix (finite, fx, fy > 0, K[2, 2] = 1), or None."""
    array = np.asarray(matrix, dtype=np.float64)
    if array.shape != (3, 3):
        return f"has shape {array.shape}, expected (3, 3)"
    return finite_problem(array) or focal_problem(array)


def positive_problem(value: float) -> str | None:
    """Why ``value`` is not a positive finite number, or None."""
    if not (np.isfinite(value) and value > 0):
        return f"is {value}, not a positive finite number"
    return None


def dtype_matches(actual: np.dtype[Any], expected: str) -> bool:
    """Whether a stored dtype is the document's ``expected`` (a numpy name, ``string`` or ``vlen_uint8``)."""
    if expected == "string":
        return h5py.check_string_dtype(actual) is not None
    if expected == "vlen_uint8":
        return bool(h5py.check_vlen_dtype(actual) == np.dtype(np.uint8))
    return bool(actual == np.dtype(expected))


def _stored_row_ranges(dataset: h5py.Dataset) -> list[tuple[int, int]]:
    """The row ranges that hold data: every chunk written (the rest reads as the fill value), or all rows."""
    rows = int(dataset.shape[0])
    if dataset.chunks is None or not hasattr(dataset.id, "chunk_iter"):
        return [(start, min(start + _BLOCK_ROWS, rows)) for start in range(0, rows, _BLOCK_ROWS)]
    chunk_rows = int(dataset.chunks[0])
    starts: set[int] = set()
    dataset.id.chunk_iter(lambda info: starts.add(int(info.chunk_offset[0])))
    return [(start, min(start + chunk_rows, rows)) for start in sorted(starts)]


def all_finite(dataset: h5py.Dataset) -> bool:
    """Whether every stored value (and the fill value of chunks never written) is finite, read block by block."""
    if dataset.ndim == 0:
        return bool(np.all(np.isfinite(np.asarray(dataset[()]))))
    fill = np.asarray(dataset.fillvalue)
    if not np.all(np.isfinite(fill)):
        return False
    return all(np.all(np.isfinite(np.asarray(dataset[start:stop]))) for start, stop in _stored_row_ranges(dataset))
