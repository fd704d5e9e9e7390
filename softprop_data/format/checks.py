"""Checks of stored values: rigid transforms (shared by the writer and the validator), dtypes, finiteness."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

__all__ = ["RIGID_TOLERANCE", "all_finite", "dtype_matches", "rigid_problem"]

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
