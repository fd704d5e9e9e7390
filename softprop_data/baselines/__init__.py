"""Reference baselines that need no deep learning: the paper's KNN and the rest shape."""

from __future__ import annotations

from softprop_data.baselines.errors import BaselineError
from softprop_data.baselines.knn import KnnModel, fit_knn
from softprop_data.baselines.run import BASELINES, BaselineRun, run_baseline

__all__ = ["BASELINES", "BaselineError", "BaselineRun", "KnnModel", "fit_knn", "run_baseline"]
