"""Training the reference networks with the paper's multi-view Chamfer loss.

The paper's defaults: Adam, learning rate 1e-4, batch 16. Each epoch ends with a validation
pass (the split's ``val`` part, else the training loss stands in) and writes ``last.pt``;
``best.pt`` keeps the lowest validation loss. ``resume`` continues from ``last.pt``.
A time budget stops training between steps, so runs fit a CPU.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from softprop_data._atomic import refuse_same_file
from softprop_data.baselines.knn import knn_stored_floats
from softprop_data.format.reader import open_dataset
from softprop_data.models.checkpoint import (
    RUN_FILE,
    TRAINING_FRAMES_FILE,
    BestEpoch,
    EpochRecord,
    ParameterCounts,
    RunDescription,
    RunNormalization,
    TrainingRecord,
    load_checkpoint,
    read_run,
    save_checkpoint,
    write_run,
    write_training_frames,
)
from softprop_data.models.data import FrameDataset, make_loader
from softprop_data.models.decoders import DECODERS
from softprop_data.models.encoder import RESNET_FEATURES
from softprop_data.models.errors import ModelError, OptionError
from softprop_data.models.loss import multiview_chamfer
from softprop_data.models.network import ModelConfig, ShapeNetwork, count_parameters
from softprop_data.models.prototypes import PROTOTYPES, make_prototype
from softprop_data.models.run_checks import range_problem
from softprop_data.splits import manifest_sha256, read_manifest

__all__ = ["RUN_OUTPUTS", "TrainConfig", "pick_device", "prototype_points", "train"]

RUN_OUTPUTS = (RUN_FILE, TRAINING_FRAMES_FILE, "last.pt", "best.pt")
"""What ``train`` writes into its run folder."""
_FLAGS = {"image_size": "--image-res", "learning_rate": "--lr", "budget_minutes": "--budget"}


@dataclass(frozen=True)
class TrainConfig:
    model: str = "deepsoro"
    epochs: int = 20
    batch_size: int = 16
    learning_rate: float = 1e-4
    image_size: tuple[int, int] = (64, 64)  # width, height
    latent: int = 512
    project: bool | None = None  # a layer from ResNet's 512 features to the latent; None: when latent is not 512
    points: int = 1024  # per view, for the prototype and the ground-truth samples
    prototype: str = "grid"
    seed: int = 0
    workers: int = 0
    device: str = "auto"
    budget_minutes: float | None = None

    def __post_init__(self) -> None:
        if self.project is None:
            object.__setattr__(self, "project", self.latent != RESNET_FEATURES)

    def check(self) -> None:
        """The options held to the ranges of run.json (``run_checks.RANGES``), so every run written reads back."""
        if self.model not in DECODERS:
            raise OptionError(f"unknown model {self.model!r}; use one of {', '.join(DECODERS)}")
        if self.prototype not in PROTOTYPES:
            raise OptionError(f"unknown prototype {self.prototype!r}; use one of {', '.join(PROTOTYPES)}")
        values: list[tuple[str, str, Any]] = [
            (name, name, getattr(self, name))
            for name in ("epochs", "batch_size", "latent", "points", "workers", "seed", "learning_rate")
        ]
        values += [("image_size", "image_side", side) for side in self.image_size]
        if self.budget_minutes is not None:
            values.append(("budget_minutes", "budget_minutes", self.budget_minutes))
        for option, bounds, value in values:
            problem = range_problem(value, bounds)
            if problem is not None:
                flag = _FLAGS.get(option, f"--{option.replace('_', '-')}")
                raise OptionError(f"training option {flag} {problem}; see docs/models.md for the ranges")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "image_size": list(self.image_size)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {key: value for key, value in data.items() if key in cls.__dataclass_fields__}
        if "image_size" in known:
            known["image_size"] = (int(known["image_size"][0]), int(known["image_size"][1]))
        return cls(**known)


@dataclass
class Progress:
    """What a progress callback sees after every step."""

    epoch: int
    epochs: int
    step: int
    steps: int
    loss: float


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


def _body_source(dataset_path: Path) -> dict[str, torch.Tensor]:
    """The dataset's prototype material in normalised units, kept in checkpoints for ``bench``."""
    with open_dataset(dataset_path) as dataset:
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


def _loaders(dataset_path: Path, split_path: Path, config: TrainConfig) -> tuple[FrameDataset, FrameDataset | None]:
    options: dict[str, Any] = {"image_size": config.image_size, "points_per_view": config.points, "seed": config.seed}
    train_set = FrameDataset.from_split(dataset_path, split_path, "train", **options)
    if len(train_set) == 0:
        raise ModelError(f"{split_path}: the train part is empty; nothing to learn from")
    names = [part.name for part in read_manifest(split_path).parts]
    val_set = FrameDataset.from_split(dataset_path, split_path, "val", **options) if "val" in names else None
    return train_set, (val_set if val_set is not None and len(val_set) > 0 else None)


def _batch_loss(
    network: ShapeNetwork, batch: dict[str, Any], prototype: torch.Tensor, device: torch.device
) -> torch.Tensor:
    codes = network.encoder(batch["images"].to(device))
    return multiview_chamfer(
        codes,
        lambda view, subset: network.decoder(view)(subset, prototype),
        batch["clouds"].to(device),
        batch["lengths"].to(device),
        batch["present"].to(device),
        network.config.views,
    )


def _model_config(train_set: FrameDataset, config: TrainConfig) -> ModelConfig:
    return ModelConfig(
        model=config.model,
        views=tuple(train_set.views),
        channels=train_set.channels,
        latent=config.latent,
        image_size=config.image_size,
        prototype=config.prototype,
        project=bool(config.project),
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
        normalization=RunNormalization(center=[float(value) for value in train_set.center], scale=train_set.scale),
        parameters=_parameter_counts(network),
        history=[],
        best=None,
    )


def _resumed(run_dir: Path, split_path: Path, config: TrainConfig) -> tuple[RunDescription, dict[str, Any]]:
    run = read_run(run_dir)
    stored = TrainConfig.from_dict(run["train"])
    if replace(stored, epochs=config.epochs, budget_minutes=config.budget_minutes, workers=config.workers) != config:
        raise ModelError(
            f"{run_dir / RUN_FILE}: --resume needs the run's own settings; only --epochs, --budget and --workers "
            "may change"
        )
    if run["split_sha256"] != manifest_sha256(split_path):
        raise ModelError(f"{split_path}: not the split {run_dir} was trained on; resume with {run['split']}")
    return run, load_checkpoint(run_dir / "last.pt")


def train(
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    run_dir: str | os.PathLike[str],
    config: TrainConfig,
    *,
    resume: bool = False,
    progress: Callable[[Progress], None] | None = None,
) -> RunDescription:
    """Train ``config.model`` on the split's train part into ``run_dir``; returns the run description."""
    config.check()
    dataset_path, split_path, run_dir = Path(dataset_path), Path(split_path), Path(run_dir)
    refuse_same_file(run_dir, [dataset_path, split_path], inside=False)
    for name in RUN_OUTPUTS:
        refuse_same_file(run_dir / name, [dataset_path, split_path])
    if not resume and (run_dir / RUN_FILE).exists():
        raise ModelError(f"{run_dir}: already holds a run; pass --resume to continue it, or choose a new folder")
    torch.manual_seed(config.seed)
    device = pick_device(config.device)
    train_set, val_set = _loaders(dataset_path, split_path, config)
    stored, state = _resumed(run_dir, split_path, config) if resume else (None, {})
    model = _model_config(train_set, config) if stored is None else ModelConfig.from_dict(stored["model"])
    network = ShapeNetwork(model).to(device)
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    if state:
        network.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
    body = state.get("body") or (_body_source(dataset_path) if config.prototype == "body" else {})
    prototype = prototype_points(config.prototype, config.points, body).to(device)
    if stored is None:
        run = _fresh_run(dataset_path, split_path, train_set, config, network)
    else:
        run = stored
        run["parameters"] = _parameter_counts(network)
    if "knn_stored_floats" not in run:
        run["knn_stored_floats"] = _knn_stored_floats(dataset_path, train_set)
    run_dir.mkdir(parents=True, exist_ok=True)
    if "training" not in run or not (run_dir / run["training"]["frame_uids_file"]).is_file():
        run["training"] = _training_record(run_dir, run["split_sha256"], train_set, val_set)
    deadline = None if config.budget_minutes is None else time.monotonic() + 60.0 * config.budget_minutes
    training = _Training(network, optimizer, prototype, device, config, train_set, deadline, progress)
    training.run_epochs(run, run_dir, val_set, first=int(state.get("epoch", 0)) + 1, body=body)
    train_set.close()
    return run


def _training_record(
    run_dir: Path, split_sha256: str, train_set: FrameDataset, val_set: FrameDataset | None
) -> TrainingRecord:
    """Write the uids trained on beside run.json, so that ``predict`` can refuse any part that holds them."""
    name = write_training_frames(run_dir, split_sha256, "train", train_set.frame_uids)
    return TrainingRecord(
        part="train", val_part=None if val_set is None else "val", frames=len(train_set), frame_uids_file=name
    )


def _knn_stored_floats(dataset_path: Path, train_set: FrameDataset) -> int:
    """What the KNN baseline would store for the same train part, to set the weights against."""
    with open_dataset(dataset_path) as dataset:
        return knn_stored_floats(dataset, [dataset.index_of(uid) for uid in train_set.frame_uids])


@dataclass
class _Training:
    network: ShapeNetwork
    optimizer: torch.optim.Optimizer
    prototype: torch.Tensor
    device: torch.device
    config: TrainConfig
    train_set: FrameDataset
    deadline: float | None
    progress: Callable[[Progress], None] | None

    def __post_init__(self) -> None:
        config = self.config
        self.loader = make_loader(
            self.train_set, batch_size=config.batch_size, shuffle=True, workers=config.workers, seed=config.seed
        )

    def loss(self, batch: dict[str, Any]) -> torch.Tensor:
        return _batch_loss(self.network, batch, self.prototype, self.device)

    def run_epochs(
        self, run: RunDescription, run_dir: Path, val_set: FrameDataset | None, first: int, body: dict[str, Any]
    ) -> None:
        """Epochs ``first`` to the last, or until the time budget ends one; checkpoints and ``run.json`` after each."""
        for epoch in range(first, self.config.epochs + 1):
            record = self.epoch(epoch, val_set)
            run["history"].append(record)
            if run["best"] is None or record["val_loss"] < run["best"]["val_loss"]:
                run["best"] = BestEpoch(
                    epoch=epoch, val_loss=record["val_loss"], val_chamfer_mm=record["val_chamfer_mm"]
                )
                save_checkpoint(run_dir / "best.pt", {"model": self.network.state_dict(), "epoch": epoch, "body": body})
            last = {"model": self.network.state_dict(), "optimizer": self.optimizer.state_dict(), "epoch": epoch}
            save_checkpoint(run_dir / "last.pt", {**last, "body": body})
            write_run(run_dir, run)
            if record["stopped_by_budget"]:
                break

    def epoch(self, epoch: int, val_set: FrameDataset | None) -> EpochRecord:
        """Train one epoch (or until the deadline), then validate on ``val_set`` if there is one."""
        started = time.monotonic()
        train_loss, steps, stopped = self.fit(epoch)
        seconds = time.monotonic() - started
        val_loss = self.validate(val_set) if val_set else train_loss
        return EpochRecord(
            epoch=epoch,
            train_loss=train_loss,
            steps=steps,
            seconds=seconds,
            stopped_by_budget=stopped,
            val_loss=val_loss,
            val_chamfer_mm=val_loss * self.train_set.scale if val_set else None,
        )

    def fit(self, epoch: int) -> tuple[float, int, bool]:
        """The mean training loss of the epoch, its steps, and whether the time budget stopped it."""
        self.network.train()
        self.train_set.set_epoch(epoch)
        total, steps = 0.0, 0
        for batch in self.loader:
            loss = self.loss(batch)
            value = float(loss.detach())
            if not math.isfinite(value):
                raise ModelError(f"training diverged at epoch {epoch} (loss {value}); lower the learning rate")
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            total, steps = total + value, steps + 1
            if self.progress is not None:
                self.progress(Progress(epoch, self.config.epochs, steps, len(self.loader), value))
            if self.deadline is not None and time.monotonic() > self.deadline:
                return total / max(steps, 1), steps, True
        return total / max(steps, 1), steps, False

    def validate(self, data: FrameDataset) -> float:
        self.network.eval()
        total, batches = 0.0, 0
        with torch.no_grad():
            for batch in make_loader(data, batch_size=self.config.batch_size, workers=0):
                total += float(self.loss(batch))
                batches += 1
        self.network.train()
        return total / max(batches, 1)
