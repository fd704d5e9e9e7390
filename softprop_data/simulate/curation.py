"""What a curator keeps of a v2 capture: no mixed pixels at depth edges, no statistical outliers.

The v2 depth images keep every sensor artefact; their ground-truth clouds are cleaned as a dataset
curator cleans a real capture (docs/simulator.md, "The cloud a curator keeps"), with the converter's
own functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.capture.cleaning import ImagePixels, jump_edge_mask, outlier_mask

__all__ = ["CURATOR_JUMP_MM", "curated_pixels"]

FloatArray = npt.NDArray[np.floating[Any]]

CURATOR_JUMP_MM = 12.0
"""The v2 clouds' jump-edge threshold: a return this far behind a neighbour's (or 1% of z) is a mixed pixel."""


def curated_pixels(
    depth: npt.NDArray[np.uint16],
    visible: npt.NDArray[np.bool_],
    camera_points: FloatArray,
    intrinsics: FloatArray | None = None,
) -> npt.NDArray[np.bool_]:
    """Which of the ``visible`` pixels (flat; ``camera_points`` their back-projections, in order) a curator
    keeps: not a mixed pixel at a depth edge (``capture.cleaning.jump_edge_mask``), not a statistical
    outlier (``capture.cleaning.outlier_mask``, the converter's step 4). ``intrinsics`` (the 3 x 3 the points were
    back-projected with) lets the outlier search start from each pixel's neighbours: the same mask, sooner."""
    pixels = np.flatnonzero(visible)
    smooth = ~jump_edge_mask(depth.astype(np.float64), CURATOR_JUMP_MM, 0.01, pixels=pixels)
    image = None
    if intrinsics is not None:
        height, width = depth.shape
        kept_pixels = pixels[smooth]
        camera = (float(intrinsics[0, 0]), float(intrinsics[0, 2]), float(intrinsics[1, 1]), float(intrinsics[1, 2]))
        image = ImagePixels(kept_pixels % width, kept_pixels // width, (height, width), camera)
    kept = pixels[smooth][~outlier_mask(camera_points[smooth], pixels=image)]
    curated = np.zeros_like(visible)
    curated[kept] = True
    return curated
