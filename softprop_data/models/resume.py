"""``--resume``: the checks that a run can be continued exactly with these inputs, and its last.pt loaded.

Refused, each in one line naming the file: no run to resume, a run of another softprop-data version
(the exact version string: any release may train differently), of other data (the dataset's
fingerprint), of another split (its sha256), with other options than ``RESUMABLE`` or another model
config, a last.pt of an older format (epochs only) and a damaged one (``load_checkpoint``).
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from softprop_data import __version__
from softprop_data.format.reader import SoftPropDataset
from softprop_data.models.checkpoint import LAST_FORMAT, RUN_FILE, RunDescription, load_checkpoint, read_run
from softprop_data.models.config import RESUMABLE, TrainConfig, option_flag
from softprop_data.models.errors import CheckpointError, ModelError
from softprop_data.models.network import ShapeNetwork
from softprop_data.splits import cited_fingerprint, manifest_sha256

__all__ = ["ResumeError", "check_resumable", "restore_last"]


class ResumeError(ModelError):
    """``--resume`` of a run that cannot be continued exactly with these inputs."""


def check_resumable(run_dir: Path, dataset: SoftPropDataset, split_path: Path, config: TrainConfig) -> RunDescription:
    """The run ``--resume`` continues, refused unless its version, data (``dataset``, the file ``train`` holds
    open), split and options are these."""
    path = run_dir / RUN_FILE
    if not path.is_file():
        raise ResumeError(f"{path}: nothing to resume (no run there); train without --resume to start it")
    run = read_run(run_dir)
    version = run.get("softprop_data_version")
    if version != __version__:
        made = f"softprop-data {version}" if version else "an older softprop-data (run.json records no version)"
        raise ResumeError(
            f"{path}: trained with {made}, not {__version__}, which may train differently; "
            "resume it with that version, or start a new run"
        )
    if cited_fingerprint(dataset) != run["dataset_fingerprint"]:
        raise ResumeError(
            f"{dataset.path}: not the data {run_dir} was trained on (another fingerprint); "
            f"resume with {run['dataset']}, or start a new run"
        )
    if run["split_sha256"] != manifest_sha256(split_path):
        raise ResumeError(f"{split_path}: not the split {run_dir} was trained on; resume with {run['split']}")
    stored = TrainConfig.from_dict(run["train"])
    for option in (item.name for item in fields(TrainConfig) if item.name not in RESUMABLE):
        if getattr(stored, option) != getattr(config, option):
            raise ResumeError(
                f"{path}: --resume needs the run's own settings ({option_flag(option)} is {getattr(stored, option)!r} "
                f"there, {getattr(config, option)!r} here); only --epochs, --steps, --eval-every, "
                "--checkpoint-every, --budget and --workers may change"
            )
    return run


def restore_last(run_dir: Path, network: ShapeNetwork, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """last.pt's state, its weights and optimiser state loaded; an older or damaged one is refused."""
    path = run_dir / "last.pt"
    state = load_checkpoint(path)
    if state.get("format") != LAST_FORMAT:
        raise ResumeError(
            f"{path}: written by an older softprop-data (epochs only, no step or random states), so it cannot "
            "be resumed exactly; start a new run"
        )
    try:
        network.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
    except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as error:
        detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(
            f"{path}: its weights or optimiser state do not fit the network in {RUN_FILE} ({detail[:200]}); "
            "restore the run folder, or start a new run"
        ) from None
    return state
