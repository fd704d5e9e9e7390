"""Reference baselines that need no deep learning: the paper's KNN, a linear map of the images, the rest shape."""

from __future__ import annotations

from softprop_data.baselines.errors import BaselineError, BaselineUsageError
from softprop_data.baselines.knn import KnnModel, fit_knn
from softprop_data.baselines.linear import LINEAR_GRID, LinearChoice, LinearGrid, LinearModel, fit_linear
from softprop_data.baselines.run import BASELINES, BaselineRun, run_baseline

__all__ = [
    "BASELINES",
    "LINEAR_GRID",
    "BaselineError",
    "BaselineRun",
    "BaselineUsageError",
    "KnnModel",
    "LinearChoice",
    "LinearGrid",
    "LinearModel",
    "fit_knn",
    "fit_linear",
    "run_baseline",
]
