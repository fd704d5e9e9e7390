"""Training the reference networks with the paper's multi-view Chamfer loss (or, for a whole-body
network, the truth surface: ``supervision``), by optimizer steps.

The paper's defaults: Adam, learning rate 1e-4, batch 16. ``TrainConfig.steps`` (or ``epochs``;
20 epochs when neither is given, or on resume the run's own length) sets the length; the same
seed on the same platform gives the same weights. The loop (``loop.py``) validates every
``eval_every`` steps on the split's ``val`` part (else the training loss stands in) and keeps the
lowest in ``best.pt``; ``last.pt`` holds all an exact resume needs. ``resume`` continues from it,
refusing a run of other data, another split, model config or softprop-data version
(``resume.py``). A time budget (``budget_minutes``) stops training between steps: it depends on
the machine's load, so it is not reproducible. A fresh run writes nothing before its first
checkpoint.

``train`` opens the dataset once and hands the handle down: the resume check, both parts' headers,
the body prototype's material and the KNN baseline's count read through it, and so do the
items of a run without workers. With ``workers`` > 0 it is closed before the workers start, so no
open handle is forked into them: each worker opens the file itself, as does validation, in the
main process, once the workers run.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from softprop_data import __version__
from softprop_data._atomic import check_output_folder, refuse_same_file
from softprop_data.baselines.knn import knn_stored_floats
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.models.checkpoint import (
    RUN_FILE,
    TRAINING_FRAMES_FILE,
    ParameterCounts,
    RunDescription,
    RunNormalization,
    TrainingRecord,
)
from softprop_data.models.config import DEFAULT_EPOCHS, RESUMABLE, TrainConfig
from softprop_data.models.curves import CURVES_CSV, CURVES_PNG, summary_lines
from softprop_data.models.data import FrameDataset
from softprop_data.models.errors import ModelError
from softprop_data.models.loop import Progress, StepLoop, TrainingInterrupted, batch_loss
from softprop_data.models.network import ModelConfig, ShapeNetwork, count_parameters
from softprop_data.models.order import restore_random_states
from softprop_data.models.placement import Placer
from softprop_data.models.prototypes import make_prototype
from softprop_data.models.resume import ResumeError, check_resumable, restore_last
from softprop_data.splits import manifest_sha256, read_manifest, training_identity

__all__ = [
    "DEFAULT_EPOCHS",
    "RESUMABLE",
    "RUN_OUTPUTS",
    "Progress",
    "ResumeError",
    "TrainConfig",
    "TrainingInterrupted",
    "pick_device",
    "prototype_points",
    "summary_lines",
    "train",
]

RUN_OUTPUTS = (RUN_FILE, TRAINING_FRAMES_FILE, "last.pt", "best.pt", CURVES_CSV, CURVES_PNG)
"""What ``train`` writes into its run folder."""
_batch_loss = batch_loss  # its name before loop.py


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ModelError(f"unknown device {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"device {name} asked for, but torch sees no CUDA device here; use --device cpu")
    return device


def _body_source(dataset: SoftPropDataset) -> dict[str, torch.Tensor]:
    """The dataset's prototype material in normalised units, kept in checkpoints for ``bench``."""
    body, normalization = dataset.body, dataset.normalization
    source = {"points": torch.from_numpy(normalization.to_normalized(body.prototype).astype(np.float32))}
    if body.rest_shape is not None and body.rest_faces is not None:
        source["vertices"] = torch.from_numpy(normalization.to_normalized(body.rest_shape).astype(np.float32))
        source["faces"] = torch.from_numpy(np.asarray(body.rest_faces, dtype=np.int64))
    return source


def prototype_points(kind: str, count: int, body_source: dict[str, torch.Tensor] | None) -> torch.Tensor:
    """(count, 3) prototype points; ``body`` draws on the material stored in the checkpoint."""
    if kind != "body":
        return torch.from_numpy(make_prototype(kind, count))
    if not body_source:
        raise ModelError("this run uses the body prototype but its checkpoint carries no body; retrain it")
    from softprop_data.records.dataset import Body, Normalization

    body = Body(
        "prototype",
        1.0,
        body_source["points"].numpy(),
        rest_shape=body_source["vertices"].numpy() if "vertices" in body_source else None,
        rest_faces=body_source["faces"].numpy() if "faces" in body_source else None,
    )
    return torch.from_numpy(make_prototype("body", count, body, Normalization(np.zeros(3), 1.0)))


def _loaders(
    dataset: SoftPropDataset, split_path: Path, config: TrainConfig
) -> tuple[FrameDataset, FrameDataset | None]:
    """The train and val parts, their headers read through ``dataset``, which their items read through too."""
    options: dict[str, Any] = {
        "dataset": dataset,
        "image_size": config.image_size,
        "points_per_view": config.points,
        "seed": config.seed,
        "geometry": _placed(config),
        "truth": config.supervision == "truth",
        "clouds": config.supervision == "clouds",
    }
    train_set = FrameDataset.from_split(dataset.path, split_path, "train", **options)
    if len(train_set) == 0:
        raise ModelError(f"{split_path}: the train part is empty; nothing to learn from")
    names = [part.name for part in read_manifest(split_path).parts]
    val_set = FrameDataset.from_split(dataset.path, split_path, "val", **options) if "val" in names else None
    return train_set, (val_set if val_set is not None and len(val_set) > 0 else None)


def _placed(config: TrainConfig) -> bool:
    """Whether the loss places the prediction in the views: the whole body learning from their clouds."""
    return config.target == "body" and config.supervision == "clouds"


def _model_config(train_set: FrameDataset, config: TrainConfig) -> ModelConfig:
    return ModelConfig(
        model=config.model,
        views=tuple(train_set.views),
        channels=train_set.channels,
        latent=config.latent,
        image_size=config.image_size,
        prototype=str(config.prototype),
        project=bool(config.project),
        target=config.target,
    )


def _parameter_counts(network: ShapeNetwork) -> ParameterCounts:
    return ParameterCounts(
        total=count_parameters(network),
        encoder=count_parameters(network.encoder),
        decoder_per_view=count_parameters(next(iter(network.decoders.values()))),
    )


def _fresh_run(
    dataset_path: Path, split_path: Path, train_set: FrameDataset, config: TrainConfig, network: ShapeNetwork
) -> RunDescription:
    return RunDescription(
        model=network.config.to_dict(),
        train=config.to_dict(),
        dataset=str(dataset_path),
        dataset_fingerprint=train_set.fingerprint,
        split=str(split_path),
        split_sha256=manifest_sha256(split_path),
        training_identity=training_identity(read_manifest(split_path)),
        normalization=RunNormalization(center=[float(value) for value in train_set.center], scale=train_set.scale),
        parameters=_parameter_counts(network),
        history=[],
        best=None,
    )


def train(
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    run_dir: str | os.PathLike[str],
    config: TrainConfig,
    *,
    resume: bool = False,
    progress: Callable[[Progress], None] | None = None,
) -> RunDescription:
    """Train ``config.model`` on the split's train part into ``run_dir``; returns the run description.

    Raises ``TrainingInterrupted`` after SIGINT (last.pt saved at a step boundary), ``ResumeError``
    where ``resume`` cannot continue exactly, ``CheckpointError`` for a damaged run folder.
    """
    config.check()
    dataset_path, split_path, run_dir = Path(dataset_path), Path(split_path), Path(run_dir)
    refuse_same_file(run_dir, [dataset_path, split_path], inside=False)
    for name in RUN_OUTPUTS:
        refuse_same_file(run_dir / name, [dataset_path, split_path])
    if not resume and (run_dir / RUN_FILE).exists():
        raise ModelError(f"{run_dir}: already holds a run; pass --resume to continue it, or choose a new folder")
    check_output_folder(run_dir / RUN_FILE)
    with open_dataset(dataset_path) as dataset:  # the one handle, handed down (see the module's doc)
        stored = check_resumable(run_dir, dataset, split_path, config) if resume else None
        if stored is not None and config.epochs is None and config.steps is None:  # the run's own length
            own = TrainConfig.from_dict(stored["train"])
            config = replace(config, epochs=own.epochs, steps=own.steps)
        torch.manual_seed(config.seed)
        device = pick_device(config.device)
        train_set, val_set = _loaders(dataset, split_path, config)
        try:
            return _train(dataset, split_path, run_dir, config, stored, device, train_set, val_set, progress)
        finally:
            train_set.close()
            if val_set is not None:
                val_set.close()


def _train(
    dataset: SoftPropDataset,
    split_path: Path,
    run_dir: Path,
    config: TrainConfig,
    stored: RunDescription | None,
    device: torch.device,
    train_set: FrameDataset,
    val_set: FrameDataset | None,
    progress: Callable[[Progress], None] | None,
) -> RunDescription:
    model = _model_config(train_set, config)
    if stored is not None and ModelConfig.from_dict(stored["model"]) != model:
        raise ResumeError(
            f"{run_dir / RUN_FILE}: its model config is not the one these data and options build; start a new run"
        )
    network = ShapeNetwork(model).to(device)
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    state = restore_last(run_dir, network, optimizer) if stored is not None else {}
    body = state.get("body") or (_body_source(dataset) if config.prototype == "body" else {})
    prototype = prototype_points(str(config.prototype), config.points, body).to(device)
    run = stored if stored is not None else _fresh_run(dataset.path, split_path, train_set, config, network)
    if "training_identity" not in run:  # a run written before 1.2, resumed on its own split (check_resumable)
        run["training_identity"] = training_identity(read_manifest(split_path))
    if "knn_stored_floats" not in run:
        run["knn_stored_floats"] = _knn_stored_floats(dataset, train_set)
    if config.workers > 0:  # the workers open the file themselves: let go of the handle before they start
        for part in (train_set, val_set):
            if part is not None:
                part.close()
        dataset.close()
    steps_per_epoch = math.ceil(len(train_set) / config.batch_size)
    eval_every = config.eval_every or steps_per_epoch
    loop = StepLoop(
        network=network,
        optimizer=optimizer,
        prototype=prototype,
        device=device,
        train_set=train_set,
        val_set=val_set,
        run=run,
        run_dir=run_dir,
        body=body,
        seed=config.seed,
        batch_size=config.batch_size,
        workers=config.workers,
        total=config.total_steps(steps_per_epoch),
        eval_every=eval_every,
        checkpoint_every=config.checkpoint_every or eval_every,
        deadline=None if config.budget_minutes is None else time.monotonic() + 60.0 * config.budget_minutes,
        progress=progress,
        placer=Placer(train_set.view_cameras, train_set.center, train_set.scale) if _placed(config) else None,
        supervision=config.supervision,
        evaluate_first=config.model == "residual" and val_set is not None,
    )
    run["train"], run["parameters"] = config.to_dict(), _parameter_counts(network)
    val_part = None if val_set is None else "val"
    run["training"] = TrainingRecord(
        part="train", val_part=val_part, frames=len(train_set), frame_uids_file=TRAINING_FRAMES_FILE
    )
    run["softprop_data_version"] = __version__
    run["steps_per_epoch"], run["selection"] = steps_per_epoch, "train" if val_set is None else "val"
    if state:
        loop.resume_from(state, run_dir / "last.pt")
        restore_random_states(state.get("random"), run_dir / "last.pt")
    run["environments"] = _environments(run.get("environments", []), loop.step, device)
    loop.run_steps()
    run["history"], run["best"], run["step"] = loop.history, loop.best, loop.step
    return run


def _environments(earlier: list[dict[str, Any]], step: int, device: torch.device) -> list[dict[str, Any]]:
    """Where each stretch of the run was trained, from which step: what a bit-exact rerun must match
    (docs/models.md, "Reproducibility": the torch thread count changes the bits)."""
    here = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "device": str(device),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
    if earlier and {key: value for key, value in earlier[-1].items() if key != "from_step"} == here:
        return earlier
    return [*earlier, {"from_step": step, **here}]


def _knn_stored_floats(dataset: SoftPropDataset, train_set: FrameDataset) -> int:
    """What the KNN baseline would store for the same train part, to set the weights against."""
    return knn_stored_floats(dataset, [dataset.index_of(uid) for uid in train_set.frame_uids])
