"""The closed forms of the linear baseline: PCA of the training shapes, and ridge regression along a path of λ.

Both go through one symmetric eigendecomposition, of the smaller of the two Gram matrices (n × n or D × D),
so that every ridge strength and every component count of the grid costs a few matrix products.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["RidgePath", "ShapePca", "ridge_path", "shape_pca", "val_errors"]

Matrix = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ShapePca:
    """The training displacements' mean d̄ (3R,), first principal directions U (K, 3R), and coefficients (N, K)."""

    mean: Matrix
    basis: Matrix
    coefficients: Matrix

    @property
    def rank(self) -> int:
        return int(self.basis.shape[0])


def shape_pca(displacements: Matrix, components: int) -> ShapePca:
    """PCA of ``displacements`` (N, 3R), mm, keeping at most ``components`` directions (fewer: the rank).

    Each direction's sign is fixed (its largest entry in magnitude is positive), so that the basis is the same
    whichever Gram matrix was decomposed.
    """
    mean = displacements.mean(axis=0)
    centred = displacements - mean
    values, vectors = _top_eigen(centred, components)
    dual = centred.shape[0] <= centred.shape[1]
    basis = (vectors.T @ centred) / np.sqrt(values)[:, None] if dual else vectors.T
    signs = np.sign(basis[np.arange(len(basis)), np.abs(basis).argmax(axis=1)]) if len(basis) else np.ones(0)
    basis = basis * signs[:, None]
    return ShapePca(mean, basis, centred @ basis.T)


def _top_eigen(centred: Matrix, components: int) -> tuple[Matrix, Matrix]:
    """The largest eigenvalues (descending, above round-off) and eigenvectors of the smaller Gram matrix."""
    gram = centred @ centred.T if centred.shape[0] <= centred.shape[1] else centred.T @ centred
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(values)[::-1][: max(components, 0)]
    values, vectors = values[order], vectors[:, order]
    keep = values > 1e-10 * max(float(values[0]) if len(values) else 0.0, 1e-300)
    return values[keep], vectors[:, keep]


@dataclass(frozen=True)
class RidgePath:
    """Ridge regression of coefficients C on features X, ready for any λ.

    With the eigendecomposition of the smaller Gram matrix (eigenvalues e), the val predictions at λ are
    ``(projected / (e + λ)) @ targets`` and the weights W (D, K) ``(primal / (e + λ)) @ targets``:
    dual (X Xᵀ = Q diag(e) Qᵀ): primal = Xᵀ Q, projected = X_val Xᵀ Q, targets = Qᵀ C;
    primal (Xᵀ X = V diag(e) Vᵀ): primal = V, projected = X_val V, targets = Vᵀ Xᵀ C.
    """

    eigenvalues: Matrix  # (r,)
    primal: Matrix  # (D, r)
    projected: Matrix  # (M, r): the val features
    targets: Matrix  # (r, K)
    scale: float  # (1/N) Σ ‖x_i‖²: λ = α · scale

    def val_predictions(self, ridge: float) -> Matrix:
        """The val frames' predicted coefficients (M, K) at α = ``ridge``."""
        return np.asarray((self.projected / (self.eigenvalues + ridge * self.scale)) @ self.targets)

    def weights(self, ridge: float, components: int) -> Matrix:
        """W (D, k) at α = ``ridge`` for the first ``components`` coefficients."""
        return np.asarray((self.primal / (self.eigenvalues + ridge * self.scale)) @ self.targets[:, :components])


def ridge_path(train: Matrix, val: Matrix, coefficients: Matrix) -> RidgePath:
    """The path of scaled training features ``train`` (N, D) to ``coefficients`` (N, K), with ``val`` (M, D)."""
    scale = float((train**2).sum() / max(len(train), 1))
    if train.shape[0] <= train.shape[1]:
        values, vectors = np.linalg.eigh(train @ train.T)
        primal = train.T @ vectors
        targets = vectors.T @ coefficients
    else:
        values, vectors = np.linalg.eigh(train.T @ train)
        primal = vectors
        targets = vectors.T @ (train.T @ coefficients)
    return RidgePath(np.clip(values, 0.0, None), primal, val @ primal, targets, max(scale, 1e-300))


def val_errors(path: RidgePath, ridge: float, val_coefficients: Matrix, val_base: Matrix) -> Matrix:
    """Σ over val frames of ‖d − d̄ − ĉ_k U_k‖² for k = 1..K (K,), mm²: U's rows are orthonormal, so each frame's
    is ‖d − d̄‖² − ‖c_k‖² + ‖c_k − ĉ_k‖², with c = U (d − d̄) its own coefficients (M, K) and ``val_base``
    its ‖d − d̄‖² (M,)."""
    predicted = path.val_predictions(ridge)
    explained = np.cumsum(val_coefficients**2, axis=1).sum(axis=0)
    missed = np.cumsum((val_coefficients - predicted) ** 2, axis=1).sum(axis=0)
    return np.asarray(val_base.sum() - explained + missed)
