"""Run folders: the network's config as JSON, its weights as a plain state dict.

A run folder holds ``run.json`` (model and training config, the dataset's fingerprint and
normalisation, the split's sha256 and training identity (1.2), the part trained on, the
softprop-data version, and one history row per evaluation), ``training_frames.json`` (the uids of the frames
trained on, which run.json names, so that ``predict`` refuses to score them), ``last.pt`` (model,
optimiser, global step, random states and the history, to resume exactly: ``LAST_FORMAT``),
``best.pt`` (the model with the lowest validation loss) and the learning curves (``curves.py``).
``run.json`` is read through ``softprop_data.textio`` (size-limited, regular files only) and every
field is held to its range (``run_checks``) before anything is built from it.
Checkpoints are read with ``torch.load(weights_only=True)``: only tensors and plain
containers load, never arbitrary objects, so a checkpoint from elsewhere cannot run code.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, NamedTuple, TypedDict, cast

import torch

from softprop_data._atomic import atomic_destination
from softprop_data.models.errors import CheckpointError
from softprop_data.models.network import ModelConfig, ShapeNetwork
from softprop_data.models.run_checks import check_run
from softprop_data.textio import dumps_strict, load_json, parse_json_text, read_text

__all__ = [
    "LAST_FORMAT",
    "RUN_FILE",
    "TRAINING_FRAMES_FILE",
    "BestEpoch",
    "BestStep",
    "EpochRecord",
    "EvalRecord",
    "LoadedRun",
    "ParameterCounts",
    "RunDescription",
    "RunNormalization",
    "TrainingRecord",
    "load_checkpoint",
    "load_network",
    "read_run",
    "read_training_frames",
    "save_checkpoint",
    "write_run",
    "write_training_frames",
]

RUN_FILE = "run.json"
RUN_SCHEMA = "softprop-run"
RUN_VERSION = "1.3.0"  # 1.1: rows by step, version, selection; 1.2: training_identity; 1.3: train.supervision,
# the residual model and its step-0 row (train_loss null); all earlier 1.x still read
RUN_LIMIT_BYTES = 64 * 1024 * 1024  # far beyond the history of a million epochs
TRAINING_FRAMES_FILE = "training_frames.json"
TRAINING_FRAMES_SCHEMA = "softprop-training-frames"
TRAINING_FRAMES_LIMIT_BYTES = 512 * 1024 * 1024  # some ten million frame uids
LAST_FORMAT = 2  # last.pt: 2 holds the step, random states and history (1, epochs only, cannot resume)
_FRAME_UID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}/[0-9]{6,12}")


class EpochRecord(TypedDict):
    """One evaluation (in runs before 1.1, one epoch); without a val part the training loss stands in
    for ``val_loss``. ``train_loss``, ``steps`` and ``seconds`` cover the steps since the previous row
    (``train_loss`` is None in a row of no step: a residual run's step 0)."""

    epoch: int
    train_loss: float | None
    steps: int
    seconds: float
    stopped_by_budget: bool
    val_loss: float
    val_chamfer_mm: float | None  # the val part's loss in mm; None without a val part


class EvalRecord(EpochRecord):
    """A history row of a run trained by steps: ``step`` is the global optimizer step evaluated at,
    ``epoch`` the epoch it lies in."""

    step: int


class BestEpoch(TypedDict):
    epoch: int
    val_loss: float
    val_chamfer_mm: float | None


class BestStep(BestEpoch):
    step: int


class ParameterCounts(TypedDict):
    total: int
    encoder: int
    decoder_per_view: int


class RunNormalization(TypedDict):
    """The training file's normalisation: mm = normalised * scale + center."""

    center: list[float]
    scale: float


class TrainingRecord(TypedDict):
    """What a run learnt from: the split's part it trained on, its val part, and the file of their uids."""

    part: str
    val_part: str | None  # used for validation only: predicting it is allowed
    frames: int
    frame_uids_file: str  # beside run.json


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
    training: TrainingRecord  # absent in runs written before it was recorded
    softprop_data_version: str  # the package that trained it; --resume refuses another (absent before 1.1)
    step: int  # optimizer steps done, as in last.pt
    steps_per_epoch: int
    selection: str  # "val": best.pt by the val part's loss; "train": no val part, by the training loss
    environments: list[dict[str, Any]]  # from_step, torch version, threads, device: what a bit-exact rerun needs
    training_identity: str  # 1.2: the split's training identity (softprop_data.splits.training_identity)


def write_run(folder: Path, run: RunDescription) -> None:
    """Write ``run`` (whatever its own schema keys say) as the current run schema."""
    body = {key: value for key, value in run.items() if key not in ("schema", "schema_version")}
    with atomic_destination(folder / RUN_FILE) as temporary:
        temporary.write_text(dumps_strict({"schema": RUN_SCHEMA, "schema_version": RUN_VERSION, **body}, indent=2))


def read_run(folder: str | os.PathLike[str]) -> RunDescription:
    """The run description of ``folder``, every field in its range (``run_checks``), or one ``CheckpointError``."""
    path = Path(folder) / RUN_FILE
    if not path.exists():
        raise CheckpointError(f"{path}: no such file; pass a folder written by `softprop-data train`")
    run = load_json(path, what="run description", limit=RUN_LIMIT_BYTES, error=CheckpointError)
    if not isinstance(run, dict) or run.get("schema") != RUN_SCHEMA:
        raise CheckpointError(f"{path}: not a softprop-data run (schema is not {RUN_SCHEMA!r})")
    if str(run.get("schema_version", "")).split(".")[0] != RUN_VERSION.split(".")[0]:
        raise CheckpointError(f"{path}: run version {run.get('schema_version')} is not {RUN_VERSION}; upgrade")
    check_run(run, str(path))
    return cast(RunDescription, run)


def write_training_frames(folder: Path, split_sha256: str, part: str, frame_uids: list[str]) -> str:
    """Write the uids trained on beside run.json; returns the file's name, which run.json records."""
    document = {"schema": TRAINING_FRAMES_SCHEMA, "split_sha256": split_sha256, "part": part, "frame_uids": frame_uids}
    with atomic_destination(folder / TRAINING_FRAMES_FILE) as temporary:
        temporary.write_text(json.dumps(document) + "\n", encoding="utf-8")
    return TRAINING_FRAMES_FILE


def read_training_frames(folder: Path, record: TrainingRecord) -> list[str]:
    """The uids a run trained on, from the file its run.json names."""
    path = folder / record["frame_uids_file"]
    text = read_text(path, what="list of training frames", limit=TRAINING_FRAMES_LIMIT_BYTES, error=CheckpointError)
    document = parse_json_text(text, source=str(path), what="list of training frames", error=CheckpointError)
    uids = document.get("frame_uids") if isinstance(document, dict) else None
    if (
        not isinstance(document, dict)
        or document.get("schema") != TRAINING_FRAMES_SCHEMA
        or not isinstance(uids, list)
        or not all(isinstance(uid, str) and _FRAME_UID.fullmatch(uid) for uid in uids)
    ):
        raise CheckpointError(
            f"{path}: not the list of training frames softprop-data train writes (schema {TRAINING_FRAMES_SCHEMA!r}, "
            "frame_uids); restore the run folder or retrain"
        )
    return uids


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
