"""The compiled jump-edge test of :func:`~softprop_data.capture.cleaning.jump_edge_mask`: one loop over the pixels.

Minima and comparisons only, plus the test's own subtraction and product (z - nearest, relative * z), each
IEEE-rounded as numpy rounds it: the same mask as the numpy code on every CPU. Imported on first use (numba takes
a moment to import); compiled once per machine and CPU, then cached.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from softprop_data._numba import exact_jit

__all__ = ["jump_edges"]


@exact_jit
def jump_edges(
    z: npt.NDArray[np.float64], pixels: npt.NDArray[np.int64], jump_mm: float, relative: float
) -> npt.NDArray[np.bool_]:
    """At each of ``pixels`` (flat indices into ``z``, (H, W)): whether it is a return (finite, > 0) lying more
    than max(``jump_mm``, ``relative`` * z) behind the nearest return among its 8 neighbours (none beyond the
    image's edges)."""
    height, width = z.shape
    out = np.zeros(pixels.shape[0], dtype=np.bool_)
    for index in range(pixels.shape[0]):
        row, column = pixels[index] // width, pixels[index] % width
        here = z[row, column]
        if not (np.isfinite(here) and here > 0.0):
            continue
        nearest = np.inf
        for r in range(max(row - 1, 0), min(row + 1, height - 1) + 1):
            for c in range(max(column - 1, 0), min(column + 1, width - 1) + 1):
                if r == row and c == column:
                    continue
                other = z[r, c]
                if np.isfinite(other) and other > 0.0 and other < nearest:
                    nearest = other
        scaled = relative * here
        threshold = jump_mm if (jump_mm != jump_mm or jump_mm > scaled) else scaled  # numpy's maximum: NaN wins
        out[index] = here - nearest > threshold
    return out
