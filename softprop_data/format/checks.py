"""Value checks shared by the writer (on records) and the validator (on files)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["RIGID_TOLERANCE", "rigid_problem"]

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
