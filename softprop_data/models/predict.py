"""Predicting with a trained run: one cloud per external view (or, for a ``--target body`` run, one
whole-body cloud written as ``/views/all``) for every frame of a split part.

The decoders take any number of prototype points (``points``, default the paper's 10,000), with
the input-independent term W1 l(g) + b1 cached. Clouds go back to mm in the body frame with the
training file's normalisation and are written in the submission format, with the measured
model time per frame (batch 1 timing excluded: this is the time at the batch size used, divided
by the frames) and the hardware.

A run never scores the frames it trained on: ``predict`` refuses a part that holds any of the
uids in the run's ``training_frames.json`` (when the split is of the same dataset), so a random
split made after a session-split run cannot leak. The val part of the training split is allowed.
The submission records the training split's sha256 (``training_split_sha256``) and its training
identity (``training_identity``, from run.json 1.2), which ``leaderboard submit`` compares with the
board's: a run trained on one board's manifest of a v3 preset predicts the other board's test part
(the same train and val parts, disjoint test sessions) and is scored there too.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from softprop_data._atomic import refuse_existing, refuse_same_file
from softprop_data.models.checkpoint import (
    RUN_FILE,
    TRAINING_FRAMES_FILE,
    RunDescription,
    load_network,
    read_run,
    read_training_frames,
)
from softprop_data.models.data import FrameDataset, make_loader
from softprop_data.models.decoders import ImprovedFoldingDecoder
from softprop_data.models.errors import ModelError, OptionError
from softprop_data.models.network import ShapeNetwork
from softprop_data.models.run_checks import range_problem
from softprop_data.models.train import pick_device, prototype_points
from softprop_data.scoring.submission import SubmissionInfo, SubmissionWriter
from softprop_data.splits import manifest_sha256, read_manifest, training_identity

__all__ = ["PredictionSummary", "hardware_name", "predict", "prepare_network", "refuse_trained_frames"]

_SHOWN_UIDS = 3


@dataclass(frozen=True)
class PredictionSummary:
    """What ``predict`` wrote: the submission, its frames and points per view, and the model's speed."""

    output: str
    method: str
    frames: int
    points: int
    runtime_ms_per_frame: float
    hardware: str

    def to_dict(self) -> dict[str, str | int | float]:
        return asdict(self)


def hardware_name(device: torch.device) -> str:
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    return f"cpu: {platform.processor() or platform.machine()}, {torch.get_num_threads()} threads"


def prepare_network(
    run_dir: str | os.PathLike[str], points: int, device: torch.device, which: str = "best"
) -> tuple[ShapeNetwork, torch.Tensor, RunDescription]:
    """The run's network in eval mode on ``device``, its ``points``-point prototype, cached, and the run."""
    network, run, body = load_network(run_dir, which)
    prototype = prototype_points(network.config.prototype, points, body).to(device)
    network.to(device).eval()
    for decoder in network.decoders.values():
        if isinstance(decoder, ImprovedFoldingDecoder):
            decoder.cache(prototype)
    return network, prototype, run


def _check_fits(network: ShapeNetwork, data: FrameDataset, run_dir: Path) -> None:
    if data.channels != network.config.channels or list(data.views) != list(network.config.views):
        raise ModelError(
            f"{data.path}: {len(data.cameras)} cameras and views {data.views} do not fit the run {run_dir} "
            f"({network.config.channels // 3} cameras, views {list(network.config.views)}); predict on a file "
            "recorded with the same rig"
        )


def predict(
    run_dir: str | os.PathLike[str],
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    part: str = "test",
    points: int = 10_000,
    batch_size: int = 16,
    device: str = "auto",
    which: str = "best",
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    allow_trained_frames: bool = False,
) -> PredictionSummary:
    """Write the submission of ``run_dir``'s network for ``part`` of the split to ``output``.

    An existing ``output`` is refused unless ``overwrite``. ``allow_trained_frames`` lifts the refusal of a part
    that holds trained frames, for a diagnosis of the training error only (benchmarks/diagnose.py); the command
    never offers it, and the leaderboard scores a board's own test part, which such a submission does not hold.
    """
    run_dir, output = Path(run_dir), Path(output)
    inputs = [run_dir / name for name in (RUN_FILE, TRAINING_FRAMES_FILE, f"{which}.pt")]
    refuse_same_file(output, [run_dir, *inputs, Path(dataset_path), Path(split_path)])
    refuse_existing(output, overwrite)
    for option, value in (("points", points), ("batch_size", batch_size)):
        problem = range_problem(value, option)
        if problem is not None:
            raise OptionError(f"--{option.replace('_', '-')} {problem}; see docs/models.md for the ranges")
    if not allow_trained_frames:
        refuse_trained_frames(run_dir, read_run(run_dir), split_path, part)
    torch_device = pick_device(device)
    network, prototype, run = prepare_network(run_dir, points, torch_device, which)
    data = FrameDataset.from_split(
        dataset_path, split_path, part, image_size=network.config.image_size, points_per_view=1, clouds=False
    )
    _check_fits(network, data, run_dir)
    center = np.asarray(run["normalization"]["center"], dtype=np.float32)
    scale = float(run["normalization"]["scale"])
    split_sha256 = manifest_sha256(split_path)
    info = SubmissionInfo(
        method=str(run.get("method") or network.config.model),
        dataset_fingerprint=data.fingerprint,
        split_sha256=split_sha256,
        description=f"softprop-data reference model {network.config.model} ({run_dir.name}, {which} checkpoint)",
        hardware=hardware_name(torch_device),
        training_split_sha256=run["split_sha256"],
        training_identity=_run_identity(run, split_path, split_sha256),
    )
    views = list(network.config.outputs)
    writer = SubmissionWriter(output, info, views)  # holds the clouds; writes only at close
    try:
        model_seconds = _predict_all(
            network, prototype, data, writer, (center, scale), batch_size, torch_device, progress
        )
    finally:
        data.close()
    runtime_ms = 1000.0 * model_seconds / max(len(data), 1)
    writer.info = SubmissionInfo(**{**info.__dict__, "runtime_ms_per_frame": runtime_ms})
    writer.close()
    return PredictionSummary(str(output), info.method, len(data), points, runtime_ms, info.hardware)


def _run_identity(run: RunDescription, split_path: str | os.PathLike[str], split_sha256: str) -> str | None:
    """The run's training identity: run.json's (1.2), else that of the split predicted when it is the run's own."""
    if "training_identity" in run:
        return run["training_identity"]
    if split_sha256 == run["split_sha256"]:
        return training_identity(read_manifest(split_path))
    return None  # an older run predicting another split: only training_split_sha256 says what it learnt from


def _trained_uids(run_dir: Path, run: RunDescription, split_path: Path, same_split: bool) -> set[str]:
    """The uids the run trained on: its record beside run.json, else (older runs) its split's train part."""
    if "training" in run:
        return set(read_training_frames(run_dir, run["training"]))
    if same_split:
        return set(read_manifest(split_path).part("train").frame_uids)
    raise ModelError(
        f"{run_dir / RUN_FILE}: records no training frames (an older run), so predicting another split than "
        f"{run['split']} could score frames it trained on; predict with that split, or retrain"
    )


def refuse_trained_frames(run_dir: Path, run: RunDescription, split_path: str | os.PathLike[str], part: str) -> None:
    """Refuse ``part`` of the split when it holds frames the run trained on (the val part of its own split is fine)."""
    split_path = Path(split_path)
    manifest = read_manifest(split_path)
    if manifest.dataset_fingerprint != run["dataset_fingerprint"]:
        return  # another dataset: its uids name other frames
    wanted = manifest.part(part).frame_uids
    same_split = manifest_sha256(split_path) == run["split_sha256"]
    trained = _trained_uids(run_dir, run, split_path, same_split)
    overlap = [uid for uid in wanted if uid in trained]
    if overlap:
        shown = ", ".join(overlap[:_SHOWN_UIDS]) + (", ..." if len(overlap) > _SHOWN_UIDS else "")
        raise ModelError(
            f"{split_path}: part {part} holds {len(overlap)} frame(s) that run {run_dir} trained on ({shown}); "
            f"scoring them would leak, so predict the test or val part of {run['split']}, or train on this split"
        )


def _predict_all(
    network: ShapeNetwork,
    prototype: torch.Tensor,
    data: FrameDataset,
    writer: SubmissionWriter,
    normalization: tuple[np.ndarray[Any, Any], float],
    batch_size: int,
    device: torch.device,
    progress: Callable[[int], None] | None,
) -> float:
    """Adds every frame's clouds (mm) to ``writer``; returns the seconds spent in the model."""
    center, scale = normalization
    views = list(network.config.outputs)
    model_seconds = 0.0
    with torch.no_grad():
        for batch in make_loader(data, batch_size=batch_size, workers=0):
            started = time.perf_counter()
            clouds = network(batch["images"].to(device), prototype)
            millimetres = {view: clouds[view].float().cpu().numpy() * scale + center for view in views}
            model_seconds += time.perf_counter() - started
            for row, uid in enumerate(batch["frame_uid"]):
                writer.add(uid, {view: millimetres[view][row] for view in views})
            if progress is not None:
                progress(len(batch["frame_uid"]))
    return model_seconds
