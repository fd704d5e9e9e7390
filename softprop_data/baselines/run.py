"""``baseline``: fit a reference baseline on a split's training part and write its submission."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import check_output_folder, refuse_existing, refuse_same_file
from softprop_data.baselines.errors import BaselineError
from softprop_data.baselines.knn import KnnModel, fit_knn
from softprop_data.baselines.linear import LINEAR_GRID, LinearChoice, LinearGrid, fit_linear
from softprop_data.baselines.rest import check_poses, rest_shape
from softprop_data.features import thumbnail_features
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionInfo, SubmissionWriter
from softprop_data.splits import (
    SplitManifest,
    check_manifest,
    cited_fingerprint,
    manifest_sha256,
    read_manifest,
    training_identity,
)

__all__ = ["BASELINES", "BaselineError", "BaselineRun", "run_baseline"]

BASELINES = ("knn", "linear", "rest")
LEARNT = ("knn", "linear")  # fitted on the train part: their submissions record the training identity
Clouds = dict[str, npt.NDArray[np.float32]]


@dataclass(frozen=True)
class BaselineRun:
    """What ``run_baseline`` wrote: the submission, its frames, and what the method cost."""

    output: str
    method: str
    frames: int
    runtime_ms_per_frame: float
    fit_seconds: float
    stored_floats: int  # floats the method keeps to predict
    pca_dims: int | None = None  # knn only: the PCA components kept
    choice: LinearChoice | None = None  # linear only: what its val part chose

    def to_dict(self) -> dict[str, object]:
        """The record as JSON: knn's ``pca_dims``; linear's choice flattened (``features``, ``components``,
        ``ridge``, ``val_vertex_rmse_mm``, ``val_rest_rmse_mm``, ``val_frames``, ``candidates``)."""
        document = dataclasses.asdict(self)
        del document["choice"]
        if self.pca_dims is None:
            del document["pca_dims"]
        if self.choice is not None:
            document.update(dataclasses.asdict(self.choice))
        return document


@dataclass(frozen=True)
class _Plan:
    """A fitted method: the submission's views, each target's clouds, and what it records."""

    views: list[str]
    predictions: Iterator[Clouds]
    stored_floats: int
    pca_dims: int | None = None
    choice: LinearChoice | None = None


def run_baseline(
    name: str,
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    part: str = "test",
    dims: int = 512,
    grid: LinearGrid = LINEAR_GRID,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BaselineRun:
    """Fit ``knn``, ``linear`` or ``rest`` on the training part, predict ``part``, write the submission to ``output``.

    ``dims`` is knn's PCA size; ``grid`` linear's candidates, chosen on the val part. An existing ``output`` is
    refused (``OutputExistsError``) unless ``overwrite``; the dataset or the split itself (``SameFileError``)
    always is.
    """
    path = Path(output)
    refuse_same_file(path, [Path(dataset_path), Path(split_path)], inside=False)
    refuse_existing(path, overwrite)
    check_output_folder(path)
    if name not in BASELINES:
        raise BaselineError(f"unknown baseline {name!r}; use one of {', '.join(BASELINES)}")
    manifest = read_manifest(split_path)
    with open_dataset(dataset_path) as dataset:
        check_manifest(manifest, dataset, str(split_path))
        targets = list(manifest.part(part).frame_uids)
        start = time.perf_counter()
        plan = _fit(name, dataset, manifest, [dataset.index_of(uid) for uid in targets], dims, grid, progress)
        split_sha256 = manifest_sha256(split_path)
        chosen = "" if plan.choice is None else f" ({plan.choice.describe()})"
        info = SubmissionInfo(
            method=name,
            dataset_fingerprint=cited_fingerprint(dataset),
            split_sha256=split_sha256,
            description=f"softprop-data reference baseline {name}{chosen}",
            hardware="cpu",
            training_split_sha256=split_sha256 if name in LEARNT else None,  # rest fits nothing
            training_identity=training_identity(manifest) if name in LEARNT else None,
        )
        writer = SubmissionWriter(path, info, plan.views)
        predict_start = time.perf_counter()
        for uid, clouds in zip(targets, plan.predictions, strict=True):
            writer.add(uid, clouds)
            if progress is not None:
                progress(1)
        runtime_ms = (time.perf_counter() - predict_start) * 1000.0 / max(len(targets), 1)
        writer.info = dataclasses.replace(info, runtime_ms_per_frame=runtime_ms)
        writer.close()
    fit_seconds = predict_start - start
    return BaselineRun(
        str(path), name, len(targets), runtime_ms, fit_seconds, plan.stored_floats, plan.pca_dims, plan.choice
    )


def _fit(
    name: str,
    dataset: SoftPropDataset,
    manifest: SplitManifest,
    targets: list[int],
    dims: int,
    grid: LinearGrid,
    progress: Callable[[int], None] | None,
) -> _Plan:
    """Fit ``name`` on the manifest's train part (linear: choosing on its val part) for the ``targets`` frames."""
    if name == "rest":
        check_poses(dataset, targets)
        rest = rest_shape(dataset)  # one whole body, which score places in each view by the pose
        return _Plan([ALL_VIEWS], ({ALL_VIEWS: rest} for _ in targets), int(rest.size))
    train = [dataset.index_of(uid) for uid in manifest.part("train").frame_uids]
    if name == "linear":
        check_poses(dataset, targets, "linear")
        names = {part.name for part in manifest.parts}
        val = [dataset.index_of(uid) for uid in manifest.part("val").frame_uids] if "val" in names else []
        linear, choice = fit_linear(dataset, train, val, grid, progress)
        predictions = ({ALL_VIEWS: linear.points(dataset, index)} for index in targets)
        return _Plan([ALL_VIEWS], predictions, linear.stored_floats(), choice=choice)
    model = fit_knn(dataset, train, dims, progress)
    predictions = (_knn_prediction(dataset, model, index) for index in targets)
    return _Plan(list(dataset.views), predictions, model.stored_floats(dataset), int(model.basis.shape[0]))


def _knn_prediction(dataset: SoftPropDataset, model: KnnModel, index: int) -> Clouds:
    projection = model.project(thumbnail_features(dataset, index))
    clouds = {}
    for view in dataset.views:
        nearest = model.nearest(projection, view)
        cloud = None if nearest is None else dataset.cloud(view, nearest)
        if cloud is None:
            raise BaselineError(f"{dataset.path}: no training frame saw view {view}; KNN cannot predict it")
        clouds[view] = cloud
    return clouds
