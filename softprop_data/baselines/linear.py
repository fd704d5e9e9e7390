"""The linear baseline: ridge regression from image features to the PCA coefficients of the truth's shape.

Learnt from the split's train part, every frame of which must store the truth (``/sessions/{s}/truth``: the
deformed ``/body/rest_shape`` vertices in the body frame, mm). With R rest vertices V₀ and a training
frame's truth T_i, its displacement is d_i = vec(T_i − V₀) (3R values, mm). PCA of the training displacements
gives their mean d̄ and the first k principal directions U_k (k × 3R, orthonormal rows); a frame's coefficients
are c = U_k (d − d̄) (mm). Its image features φ (``linear_features``) are scaled by the training statistics,
x = (φ − μ_φ) / σ_φ, and ridge regression maps them to the coefficients, in closed form:

    W = argmin_W Σ_i ‖x_i W − c_i‖² + λ ‖W‖²  =  Xᵀ (X Xᵀ + λ I)⁻¹ C,   λ = α · (1/N) Σ_i ‖x_i‖²,

so that α is free of the features' units. A frame is predicted as V̂ = V₀ + d̄ + (x W) U_k (mm); with k = 0
it is V̂ = V₀ exactly (no displacement, not even the mean). Its submission, ``/views/all`` in the body frame,
is V̂ sampled at the rest baseline's 10,000 places on the surface (the same triangles and barycentric weights,
``metrics.oracle.surface_barycentrics``), so that at k = 0 it is ``rest`` bit for bit; ``score`` places it in
each view by the frame's pose.

The features, k and α are chosen on the split's val part, every frame of which must store the truth too: each
candidate of the grid (``LINEAR_GRID``) is fitted on train and rated by its val vertex RMSE,
sqrt(Σ_frames Σ_vertices ‖v̂ − v‖² / (M R)) (mm, over the M val frames), lowest first, k = 0 (the rest shape)
included; a tie goes to the earlier candidate (fewer components, then a stronger ridge). The test part is
never read to choose. Deterministic: no random draws but the rest sampling's fixed seed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from softprop_data.baselines.errors import BaselineUsageError
from softprop_data.baselines.linear_features import FEATURES, FeatureScaler, FeatureSpec, fit_scaler, frame_features
from softprop_data.baselines.linear_ridge import Matrix, RidgePath, ShapePca, ridge_path, shape_pca, val_errors
from softprop_data.baselines.rest import REST_SAMPLES, REST_SEED
from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics.oracle import interpolate_surface, surface_barycentrics

__all__ = ["LINEAR_GRID", "LinearChoice", "LinearGrid", "LinearModel", "fit_linear"]

Progress = Callable[[int], None] | None


@dataclass(frozen=True)
class LinearGrid:
    """The candidates: feature names (``linear_features.FEATURES``), component counts k, ridge strengths α."""

    features: tuple[str, ...]
    components: tuple[int, ...]  # 0 is the rest shape; counts above the training displacements' rank are skipped
    ridges: tuple[float, ...]  # α, relative to the mean squared norm of the scaled training features

    def __post_init__(self) -> None:
        unknown = [name for name in self.features if name not in FEATURES]
        if unknown or not self.features:
            raise BaselineUsageError(f"linear features {list(self.features)}: use some of {', '.join(FEATURES)}")
        if not self.components or min(self.components) < 0:
            raise BaselineUsageError(f"linear components {list(self.components)}: give counts of 0 or more")
        if not self.ridges or not all(np.isfinite(ridge) and ridge > 0 for ridge in self.ridges):
            raise BaselineUsageError(f"linear ridges {list(self.ridges)}: give finite strengths above 0")


LINEAR_GRID = LinearGrid(
    features=tuple(FEATURES),
    components=(0, 1, 2, 4, 8, 16, 32, 64),
    ridges=(1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0),
)


@dataclass(frozen=True)
class LinearChoice:
    """What val chose, and what it gave: features and α are None where k = 0 (the rest shape) won."""

    features: str | None
    components: int
    ridge: float | None
    val_vertex_rmse_mm: float
    val_rest_rmse_mm: float  # the rest shape's (zero displacement) val vertex RMSE, for comparison
    val_frames: int
    candidates: int

    def describe(self) -> str:
        """One line: what won, and the val errors against the rest shape's."""
        chosen = "the rest shape" if self.features is None else f"{self.features}, k = {self.components}, "
        chosen += "" if self.ridge is None else f"ridge {self.ridge:g}"
        return (
            f"val chose {chosen} of {self.candidates} candidates: val vertex RMSE {self.val_vertex_rmse_mm:.2f} mm "
            f"(rest {self.val_rest_rmse_mm:.2f} mm; {self.val_frames} val frame(s))"
        )


@dataclass(frozen=True)
class LinearModel:
    """The fitted map from a frame's features to its predicted surface samples (``points``)."""

    features: str | None  # None: k = 0, no features read
    scaler: FeatureScaler | None
    weights: npt.NDArray[np.float64]  # (D, k): scaled features -> PCA coefficients (mm)
    mean_displacement: npt.NDArray[np.float64]  # (3R,) d̄, mm
    basis: npt.NDArray[np.float64]  # (k, 3R) U_k
    rest: npt.NDArray[np.float64]  # (R, 3) V₀, mm
    corners: npt.NDArray[np.intp]  # (REST_SAMPLES, 3) the rest samples' triangle corners
    barycentric: npt.NDArray[np.float64]  # (REST_SAMPLES, 3) and weights

    def vertices(self, dataset: SoftPropDataset, index: int) -> npt.NDArray[np.float64]:
        """V̂ (R, 3) of frame ``index``, mm in the body frame: V₀ + d̄ + (x W) U_k, or V₀ where k = 0."""
        if self.features is None or self.scaler is None:
            return self.rest
        scaled = self.scaler.apply(frame_features(dataset, index, [FEATURES[self.features]])[self.features])
        displacement = self.mean_displacement + (scaled @ self.weights) @ self.basis
        return self.rest + displacement.reshape(self.rest.shape)

    def points(self, dataset: SoftPropDataset, index: int) -> npt.NDArray[np.float32]:
        """V̂ at the rest baseline's sample places (REST_SAMPLES, 3), mm in the body frame: ``/views/all``."""
        return interpolate_surface(self.vertices(dataset, index), self.corners, self.barycentric).astype(np.float32)

    def stored_floats(self) -> int:
        """Numbers kept to predict: the samples alone at k = 0; else the scaling, W, d̄, U_k, V₀ and the samples'
        corners and weights."""
        if self.features is None or self.scaler is None:
            return 3 * REST_SAMPLES
        kept = (self.scaler.mean, self.scaler.scale, self.weights, self.mean_displacement, self.basis, self.rest)
        return int(sum(array.size for array in kept) + self.corners.size + self.barycentric.size)


def fit_linear(
    dataset: SoftPropDataset,
    train: Sequence[int],
    val: Sequence[int],
    grid: LinearGrid = LINEAR_GRID,
    progress: Progress = None,
) -> tuple[LinearModel, LinearChoice]:
    """Fit every candidate of ``grid`` on the ``train`` frames, choose on the ``val`` frames; the chosen model."""
    rest, corners, barycentric = _rest_surface(dataset)
    _check_parts(dataset, train, val)
    train_shapes = _displacements(dataset, train, rest, "train", progress)
    val_shapes = _displacements(dataset, val, rest, "val", progress)
    pca = shape_pca(train_shapes, max(grid.components))
    specs = [FEATURES[name] for name in grid.features]
    train_rows, val_rows = _feature_rows(dataset, train, specs), _feature_rows(dataset, val, specs)
    paths = {
        spec.name: _path(train_rows[spec.name], val_rows[spec.name], spec.standardise, pca.coefficients)
        for spec in specs
    }
    choice = _choose(paths, grid, pca, val_shapes, len(rest))
    if choice.features is None or choice.ridge is None:
        empty = np.zeros((0, 0))
        return LinearModel(None, None, empty, pca.mean, empty, rest, corners, barycentric), choice
    scaler, path = paths[choice.features]
    weights = path.weights(choice.ridge, choice.components)
    basis = pca.basis[: choice.components]
    return LinearModel(choice.features, scaler, weights, pca.mean, basis, rest, corners, barycentric), choice


def _path(
    train: npt.NDArray[np.float32], val: npt.NDArray[np.float32], standardise: bool, coefficients: Matrix
) -> tuple[FeatureScaler, RidgePath]:
    scaler = fit_scaler(train, standardise)
    return scaler, ridge_path(scaler.apply(train), scaler.apply(val), coefficients)


def _choose(
    paths: dict[str, tuple[FeatureScaler, RidgePath]],
    grid: LinearGrid,
    pca: ShapePca,
    val_shapes: Matrix,
    vertices: int,
) -> LinearChoice:
    """The candidate of least val vertex RMSE: the rest shape first, then by features, k ascending, α descending."""
    count = len(val_shapes) * vertices
    rest_rmse = float(np.sqrt((val_shapes**2).sum() / count))
    best: tuple[float, int, str | None, float | None] = (rest_rmse, 0, None, None)
    components = [k for k in grid.components if 0 < k <= pca.rank]
    ridges = sorted(grid.ridges, reverse=True)
    val_coefficients = (val_shapes - pca.mean) @ pca.basis.T
    val_base = ((val_shapes - pca.mean) ** 2).sum(axis=1)
    for name, (_, path) in paths.items():
        errors = np.stack([val_errors(path, ridge, val_coefficients, val_base) for ridge in ridges])
        for k in components:
            for row, ridge in enumerate(ridges):
                rmse = float(np.sqrt(max(float(errors[row, k - 1]), 0.0) / count))
                if rmse < best[0]:
                    best = (rmse, k, name, ridge)
    candidates = 1 + len(paths) * len(ridges) * len(components)
    return LinearChoice(best[2], best[1], best[3], best[0], rest_rmse, len(val_shapes), candidates)


def _check_parts(dataset: SoftPropDataset, train: Sequence[int], val: Sequence[int]) -> None:
    if not train:
        raise BaselineUsageError(f"{dataset.path}: the split has no train frames to learn from")
    if not val:
        raise BaselineUsageError(
            f"{dataset.path}: the split has no val frames, and the linear baseline chooses its features, components "
            "and ridge on val: make a split with a val part (split --val-ratio or --val-sessions, or a --preset board)"
        )


def _rest_surface(
    dataset: SoftPropDataset,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """V₀ (R, 3) and the rest baseline's sample places on it; a body without a rest mesh stores no truth."""
    body = dataset.body
    if body.rest_shape is None or body.rest_faces is None or not len(body.rest_faces):
        raise BaselineUsageError(
            f"{dataset.path}: /body has no rest mesh (rest_shape and rest_faces), so no frame stores the truth the "
            "linear baseline learns from; use knn or rest, or a dataset with truth (simulate)"
        )
    rest = np.asarray(body.rest_shape, np.float64)
    corners, barycentric = surface_barycentrics(rest, body.rest_faces, REST_SAMPLES, REST_SEED)
    return rest, corners, barycentric


def _displacements(
    dataset: SoftPropDataset, indices: Sequence[int], rest: npt.NDArray[np.float64], part: str, progress: Progress
) -> npt.NDArray[np.float64]:
    """d_i = vec(T_i − V₀) (n, 3R), mm; a frame of ``part`` without truth is refused, naming the first."""
    rows, missing = [], []
    for index in indices:
        truth = dataset.truth(index)
        if truth is None:
            missing.append(dataset.frame_ref(index).uid)
        else:
            rows.append((np.asarray(truth, np.float64) - rest).reshape(-1))
        if progress is not None:
            progress(1)
    if missing:
        raise BaselineUsageError(
            f"{dataset.path}: {len(missing)} of the {len(indices)} {part} frame(s) store no truth (first: "
            f"{missing[0]}); the linear baseline learns and chooses from the truth "
            "(/sessions/<s>/truth), so use a dataset with truth (simulate) or knn or rest"
        )
    return np.stack(rows)


def _feature_rows(
    dataset: SoftPropDataset, indices: Sequence[int], specs: Sequence[FeatureSpec]
) -> dict[str, npt.NDArray[np.float32]]:
    """Every candidate's unscaled features of the frames (n, D), each frame's images read once."""
    frames = [frame_features(dataset, index, specs) for index in indices]
    return {name: np.stack([frame[name] for frame in frames]) for name in frames[0]}
