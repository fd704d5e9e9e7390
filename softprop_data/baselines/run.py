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
from softprop_data.baselines.rest import check_poses, rest_shape
from softprop_data.features import thumbnail_features
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionInfo, SubmissionWriter
from softprop_data.splits import check_manifest, cited_fingerprint, manifest_sha256, read_manifest, training_identity

__all__ = ["BASELINES", "BaselineError", "BaselineRun", "run_baseline"]

BASELINES = ("knn", "rest")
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

    def to_dict(self) -> dict[str, object]:
        document = dataclasses.asdict(self)
        if self.pca_dims is None:
            del document["pca_dims"]
        return document


def run_baseline(
    name: str,
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    part: str = "test",
    dims: int = 512,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BaselineRun:
    """Fit ``knn`` or ``rest`` on the training part, predict ``part``, write the submission to ``output``.

    An existing ``output`` is refused (``OutputExistsError``) unless ``overwrite``; the dataset or the
    split itself (``SameFileError``) always is.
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
        train = [dataset.index_of(uid) for uid in manifest.part("train").frame_uids]
        targets = list(manifest.part(part).frame_uids)
        pca_dims: int | None = None
        start = time.perf_counter()
        predictions: Iterator[Clouds]
        if name == "rest":
            check_poses(dataset, [dataset.index_of(uid) for uid in targets])
            rest = rest_shape(dataset)
            views = [ALL_VIEWS]  # one whole body, which score places in each view by the pose
            predictions = ({ALL_VIEWS: rest} for _ in targets)
            stored_floats = int(rest.size)
        else:
            model = fit_knn(dataset, train, dims, progress)
            views = list(dataset.views)
            stored_floats = model.stored_floats(dataset)
            pca_dims = int(model.basis.shape[0])
            predictions = (_knn_prediction(dataset, model, dataset.index_of(uid)) for uid in targets)
        split_sha256 = manifest_sha256(split_path)
        info = SubmissionInfo(
            method=name,
            dataset_fingerprint=cited_fingerprint(dataset),
            split_sha256=split_sha256,
            description=f"softprop-data reference baseline {name}",
            hardware="cpu",
            training_split_sha256=split_sha256 if name == "knn" else None,  # rest fits nothing
            training_identity=training_identity(manifest) if name == "knn" else None,
        )
        writer = SubmissionWriter(path, info, views)
        predict_start = time.perf_counter()
        for uid, clouds in zip(targets, predictions, strict=True):
            writer.add(uid, clouds)
            if progress is not None:
                progress(1)
        runtime_ms = (time.perf_counter() - predict_start) * 1000.0 / max(len(targets), 1)
        writer.info = dataclasses.replace(info, runtime_ms_per_frame=runtime_ms)
        writer.close()
    return BaselineRun(str(path), name, len(targets), runtime_ms, predict_start - start, stored_floats, pca_dims)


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
