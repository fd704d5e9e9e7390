"""Run folders: the network's config as JSON, its weights as a plain state dict.

A run folder holds ``run.json`` (model and training config, the dataset's fingerprint and
normalisation, the split's sha256, and the per-epoch history), ``last.pt`` (model, optimiser
and epoch, to resume) and ``best.pt`` (the model with the lowest validation loss).
Checkpoints are read with ``torch.load(weights_only=True)``: only tensors and plain
containers load, never arbitrary objects, so a checkpoint from elsewhere cannot run code.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, NamedTuple, TypedDict, cast

import torch

from softprop_data._atomic import atomic_destination
from softprop_data.models.errors import CheckpointError
from softprop_data.models.network import ModelConfig, ShapeNetwork

__all__ = [
    "RUN_FILE",
    "BestEpoch",
    "EpochRecord",
    "LoadedRun",
    "ParameterCounts",
    "RunDescription",
    "RunNormalization",
    "load_checkpoint",
    "load_network",
    "read_run",
    "save_checkpoint",
    "write_run",
]

RUN_FILE = "run.json"
RUN_SCHEMA = "softprop-run"
RUN_VERSION = "1.0.0"


class EpochRecord(TypedDict):
    """One epoch of training; without a val part the training loss stands in for ``val_loss``."""

    epoch: int
    train_loss: float
    steps: int
    seconds: float
    stopped_by_budget: bool
    val_loss: float
    val_chamfer_mm: float | None  # the val part's loss in mm; None without a val part


class BestEpoch(TypedDict):
    epoch: int
    val_loss: float
    val_chamfer_mm: float | None


class ParameterCounts(TypedDict):
    total: int
    encoder: int
    decoder_per_view: int


class RunNormalization(TypedDict):
    """The training file's normalisation: mm = normalised * scale + center."""

    center: list[float]
    scale: float


class _RunKeys(TypedDict):
    model: dict[str, Any]  # ModelConfig.to_dict()
    train: dict[str, Any]  # TrainConfig.to_dict()
    dataset: str
    dataset_fingerprint: str
    split: str
    split_sha256: str
    normalization: RunNormalization
    parameters: ParameterCounts
    history: list[EpochRecord]
    best: BestEpoch | None


class RunDescription(_RunKeys, total=False):
    """``run.json``: what was trained on what, and how each epoch went."""

    schema: str  # as read back from run.json
    schema_version: str
    knn_stored_floats: int  # what the KNN baseline would store for the same train part
    method: str  # a name for submissions other than the model's


def write_run(folder: Path, run: RunDescription) -> None:
    """Write ``run`` (whatever its own schema keys say) as the current run schema."""
    body = {key: value for key, value in run.items() if key not in ("schema", "schema_version")}
    with atomic_destination(folder / RUN_FILE) as temporary:
        temporary.write_text(json.dumps({"schema": RUN_SCHEMA, "schema_version": RUN_VERSION, **body}, indent=2))


def read_run(folder: str | os.PathLike[str]) -> RunDescription:
    path = Path(folder) / RUN_FILE
    try:
        run = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such file; pass a folder written by `softprop-data train`") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path}: not a readable run description ({error}); retrain or restore it") from None
    if not isinstance(run, dict) or run.get("schema") != RUN_SCHEMA:
        raise CheckpointError(f"{path}: not a softprop-data run (schema is not {RUN_SCHEMA!r})")
    if str(run.get("schema_version", "")).split(".")[0] != RUN_VERSION.split(".")[0]:
        raise CheckpointError(f"{path}: run version {run.get('schema_version')} is not {RUN_VERSION}; upgrade")
    return cast(RunDescription, run)


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    with atomic_destination(path) as temporary:
        torch.save(state, temporary)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint's dict of plain state, refusing anything ``weights_only`` cannot load."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint; train first, or pass the right run folder") from None
    except Exception as error:  # untrusted bytes: whatever the loader refuses or trips on gets one answer
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(
            f"{path}: not a loadable plain state-dict checkpoint ({first_line[:200]}); "
            "only tensors and plain containers are accepted"
        ) from None
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise CheckpointError(f"{path}: not a softprop-data checkpoint (no 'model' state dict)")
    return state


class LoadedRun(NamedTuple):
    network: ShapeNetwork
    run: RunDescription
    body: dict[str, torch.Tensor]  # the body prototype's material, empty unless the run folds the body


def load_network(folder: str | os.PathLike[str], which: str = "best") -> LoadedRun:
    """The network of a run folder with its ``best`` (or ``last``) weights, the run description and body."""
    run = read_run(folder)
    try:
        config = ModelConfig.from_dict(run["model"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{Path(folder) / RUN_FILE}: bad model config ({error!r})") from None
    network = ShapeNetwork(config)
    path = Path(folder) / f"{which}.pt"
    state = load_checkpoint(path)
    try:
        network.load_state_dict(state["model"])
    except RuntimeError as error:
        detail = str(error).strip().splitlines()[0]
        raise CheckpointError(f"{path}: weights do not fit the network in {RUN_FILE} ({detail[:200]})") from None
    return LoadedRun(network, run, dict(state.get("body") or {}))
