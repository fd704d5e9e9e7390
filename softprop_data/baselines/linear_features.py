"""The image features the linear baseline chooses among (on the split's val part), and their training scaling.

Each is every internal camera's image area-averaged to a square thumbnail (``features.camera_thumbnails``),
in [0, 1], flattened and concatenated in camera order:

- ``thumb14``: 14x14, as it is: KNN's space (``features.thumbnail_features``);
- ``thumb14-std``: 14x14, each camera's thumbnail less its own mean per colour (a frame's brightness), then
  every value standardised by the training frames' mean and standard deviation;
- ``thumb24``: 24x24, as it is.

Tried on the val parts of scaled toy-v3 and balloon-v3 and left out (docs/models.md): 32x32 thumbnails,
image gradients (Sobel, grey), PCA-whitened features and standardisation without the mean removal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.features import thumbnails_by_size
from softprop_data.format.reader import SoftPropDataset

__all__ = ["FEATURES", "FeatureScaler", "FeatureSpec", "fit_scaler", "frame_features"]


@dataclass(frozen=True)
class FeatureSpec:
    """One candidate: the thumbnail side (px) and whether each camera's mean is removed and values standardised."""

    name: str
    size: int
    standardise: bool


FEATURES: dict[str, FeatureSpec] = {
    spec.name: spec
    for spec in (
        FeatureSpec("thumb14", 14, False),
        FeatureSpec("thumb14-std", 14, True),
        FeatureSpec("thumb24", 24, False),
    )
}


@dataclass(frozen=True)
class FeatureScaler:
    """The training statistics: a frame's features become ``(x - mean) / scale`` (scale 1 unless standardised)."""

    mean: npt.NDArray[np.float64]  # (D,)
    scale: npt.NDArray[np.float64]  # (D,)

    def apply(self, rows: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
        return np.asarray((np.asarray(rows, np.float64) - self.mean) / self.scale)


def fit_scaler(rows: npt.NDArray[np.floating], standardise: bool) -> FeatureScaler:
    """Centre on the training rows (N, D); standardised, divide by their deviation (1 where it is ~0 on train)."""
    matrix = np.asarray(rows, np.float64)
    mean = matrix.mean(axis=0)
    scale = np.ones_like(mean)
    if standardise:
        deviation = matrix.std(axis=0)
        flat = deviation <= 1e-6 * max(float(deviation.max(initial=0.0)), 1e-300)
        scale = np.where(flat, 1.0, deviation)
    return FeatureScaler(mean, scale)


def frame_features(
    dataset: SoftPropDataset, index: int, specs: Sequence[FeatureSpec]
) -> dict[str, npt.NDArray[np.float32]]:
    """Frame ``index``'s unscaled features for each of ``specs`` (each thumbnail size computed once)."""
    thumbnails = thumbnails_by_size(dataset, index, tuple(sorted({spec.size for spec in specs})))
    return {spec.name: _vector(thumbnails[spec.size], spec.standardise) for spec in specs}


def _vector(thumbnails: list[npt.NDArray[np.uint8]], centre_cameras: bool) -> npt.NDArray[np.float32]:
    scaled = [thumbnail.astype(np.float32) / np.float32(255.0) for thumbnail in thumbnails]
    if centre_cameras:
        scaled = [values - values.mean(axis=(0, 1), keepdims=True) for values in scaled]
    return np.concatenate([values.reshape(-1) for values in scaled]).astype(np.float32)
