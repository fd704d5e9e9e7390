"""The paper's KNN baseline: 14x14 images, PCA, the nearest training frame's cloud per view.

Every internal image is area-downsampled to 14x14, all cameras are flattened into one vector,
PCA keeps ``dims`` components (default 512, capped by the training size), and each test frame
copies the cloud of its nearest training frame (exact search, L2 in PCA space) that saw the view.
What it stores, counted in floats: the PCA basis and mean, every training frame's projection, and
every training cloud it may copy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.features import thumbnail_features
from softprop_data.format.reader import SoftPropDataset

__all__ = ["KnnModel", "fit_knn", "knn_stored_floats"]


@dataclass(frozen=True)
class KnnModel:
    mean: npt.NDArray[np.float32]  # (D,)
    basis: npt.NDArray[np.float32]  # (K, D)
    projections: npt.NDArray[np.float32]  # (N, K), one per training frame
    train_indices: tuple[int, ...]  # dataset frame indices of the training frames
    present: dict[str, npt.NDArray[np.bool_]]  # view -> (N,) whether that training frame has the view

    def project(self, features: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        return np.asarray((features - self.mean) @ self.basis.T, dtype=np.float32)

    def nearest(self, projection: npt.NDArray[np.float32], view: str) -> int | None:
        """The dataset index of the nearest training frame that saw ``view``, or None if none did."""
        candidates = np.flatnonzero(self.present[view])
        if len(candidates) == 0:
            return None
        distances = ((self.projections[candidates] - projection) ** 2).sum(axis=1)
        return self.train_indices[int(candidates[int(np.argmin(distances))])]

    def stored_floats(self, dataset: SoftPropDataset) -> int:
        """Floats the model keeps: PCA basis and mean, training projections, and the training clouds."""
        clouds = _cloud_floats(dataset, self.train_indices)
        return int(self.mean.size + self.basis.size + self.projections.size + clouds)


def fit_knn(
    dataset: SoftPropDataset, train_indices: list[int], dims: int = 512, progress: Callable[[int], None] | None = None
) -> KnnModel:
    """PCA over the training frames' thumbnails, keeping ``dims`` components (at most N - 1)."""
    features = []
    for index in train_indices:
        features.append(thumbnail_features(dataset, index))
        if progress is not None:
            progress(1)
    matrix = np.stack(features)
    mean = matrix.mean(axis=0)
    centred = matrix - mean
    keep = max(1, min(dims, len(train_indices) - 1, matrix.shape[1]))
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    basis = vt[:keep].astype(np.float32)
    present = {
        view: np.array([dataset.cloud(view, index) is not None for index in train_indices]) for view in dataset.views
    }
    return KnnModel(
        mean.astype(np.float32), basis, (centred @ basis.T).astype(np.float32), tuple(train_indices), present
    )


def knn_stored_floats(dataset: SoftPropDataset, train_indices: list[int], dims: int = 512) -> int:
    """What ``fit_knn(dataset, train_indices, dims).stored_floats(dataset)`` would count, without fitting."""
    features = thumbnail_features(dataset, train_indices[0]).size
    keep = max(1, min(dims, len(train_indices) - 1, features))
    return int(features + keep * features + len(train_indices) * keep + _cloud_floats(dataset, train_indices))


def _cloud_floats(dataset: SoftPropDataset, indices: Sequence[int]) -> int:
    """xyz floats of every cloud of these frames, counted from the offsets (no points are read)."""
    return 3 * sum(dataset.cloud_size(view, index) for view in dataset.views for index in indices)
