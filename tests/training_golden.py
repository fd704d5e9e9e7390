"""A training golden: what today's ``train`` gives on a scaled preset, so that new model options leave the defaults'
numbers alone.

Each case trains a few committed steps, on one torch thread, from ``simulate --preset balloon-v3 --scale 0.005`` and
its interp board, and records the loss history (every row's train and val loss) and a sha256 of ``last.pt``'s weights
(every tensor's name, dtype, shape and bytes, in sorted name order). The weights' bits depend on the CPU kind and the
torch build (docs/models.md, "Reproducibility"), so the golden also records both; elsewhere the losses are compared to
a relative 1e-4 and the hash is not.

Regenerate (only with the code the golden pins; it exists to catch changes)::

    .venv/bin/python tests/training_golden.py tests/data/training-golden.json
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.models import TrainConfig, train

PRESET, SCALE, BOARD = "balloon-v3", 0.005, "interp"
COMMON: dict[str, Any] = {"steps": 6, "eval_every": 2, "batch_size": 4, "image_size": (32, 32), "points": 256}
CASES: dict[str, dict[str, Any]] = {
    "views-grid": {},  # the paper's configuration: a decoder per view, the grid, cloud supervision
    "body-body": {"target": "body", "prototype": "body"},  # the reference body entry's options
}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def weights_digest(state: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256(b"softprop-training-golden/1\n")
    for name in sorted(state):
        tensor = state[name].detach().contiguous().cpu()
        digest.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        digest.update(tensor.numpy().tobytes() if tensor.dtype != torch.bfloat16 else tensor.float().numpy().tobytes())
    return digest.hexdigest()


def make_data(root: Path) -> tuple[Path, Path]:
    dataset, split = root / "data.h5", root / "split.json"
    commands = [
        ["simulate", "--preset", PRESET, "--scale", str(SCALE), "-o", str(dataset)],
        ["split", str(dataset), "--preset", PRESET, "--board", BOARD, "-o", str(split)],
    ]
    for command in commands:
        result = CliRunner().invoke(main, command)
        if result.exit_code != 0:
            raise RuntimeError(f"{' '.join(command)}: {result.output}")
    return dataset, split


def run_case(dataset: Path, split: Path, run_dir: Path, options: dict[str, Any]) -> dict[str, Any]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = train(dataset, split, run_dir, TrainConfig(**COMMON, **options, device="cpu"))
    finally:
        torch.set_num_threads(threads)
    state = torch.load(run_dir / "last.pt", weights_only=True)["model"]
    return {
        "history": [{key: row[key] for key in ("step", "train_loss", "val_loss")} for row in run["history"]],
        "weights_sha256": weights_digest(state),
    }


def generate() -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        dataset, split = make_data(root)
        cases = {name: run_case(dataset, split, root / name, options) for name, options in CASES.items()}
    return {
        "preset": PRESET,
        "scale": SCALE,
        "board": BOARD,
        "common": COMMON,
        "cases": cases,
        "cpu": cpu_model(),
        "torch": torch.__version__,
    }


if __name__ == "__main__":
    Path(sys.argv[1]).write_text(json.dumps(generate(), indent=1) + "\n")
