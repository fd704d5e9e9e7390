"""The data order of training and the random states a checkpoint carries, so that resuming is exact.

Each epoch's order is a permutation drawn from (seed, epoch) alone (sha256 of their text seeds
numpy's PCG64, which gives the same permutation on every platform), so a run resumed at global
step s starts epoch ``s // steps_per_epoch + 1`` at batch ``s % steps_per_epoch`` without reading
the batches before it. Point sampling is drawn from (seed + epoch, uid, view) in ``data.py``.

The global random states (torch's CPU and CUDA generators, numpy's legacy generator, Python's
``random``) are kept as tensors and plain numbers, so that a checkpoint still loads with
``torch.load(weights_only=True)``; training draws from none of them today, but a layer that did
(dropout, say) would still resume exactly.
"""

from __future__ import annotations

import hashlib
import math
import random
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.utils.data

from softprop_data.models.errors import CheckpointError

__all__ = ["EpochBatches", "epoch_order", "order_seed", "random_states", "restore_random_states"]


def order_seed(seed: int, epoch: int) -> int:
    """A 63-bit seed from the text of (seed, epoch): the same in every process and on every platform."""
    digest = hashlib.sha256(f"softprop-order/{seed}/{epoch}".encode()).digest()
    return int.from_bytes(digest[:8], "little") & (2**63 - 1)


def epoch_order(seed: int, epoch: int, size: int) -> npt.NDArray[np.int64]:
    """The order in which epoch ``epoch`` visits the ``size`` training frames."""
    return np.random.default_rng(order_seed(seed, epoch)).permutation(size).astype(np.int64)


class EpochBatches(torch.utils.data.Sampler[list[int]]):
    """The batches of one epoch (the last one may be short), from batch ``skip`` on; ``start`` picks both."""

    def __init__(self, size: int, batch_size: int, seed: int) -> None:
        self.size, self.batch_size, self.seed = size, batch_size, seed
        self.steps_per_epoch = math.ceil(size / batch_size)
        self.epoch, self.skip = 1, 0

    def start(self, epoch: int, skip: int) -> None:
        """The next iteration is epoch ``epoch`` (from 1), without its first ``skip`` batches."""
        self.epoch, self.skip = epoch, skip

    def __iter__(self) -> Iterator[list[int]]:
        order = epoch_order(self.seed, self.epoch, self.size)
        for first in range(self.skip * self.batch_size, self.size, self.batch_size):
            yield [int(index) for index in order[first : first + self.batch_size]]

    def __len__(self) -> int:
        return self.steps_per_epoch - self.skip


def random_states() -> dict[str, Any]:
    """The global random states, as tensors and plain numbers (``weights_only`` loadable)."""
    kind, keys, position, has_gauss, gauss = np.random.get_state(legacy=True)
    version, words, gauss_next = random.getstate()
    states: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": str(kind),
            "keys": torch.from_numpy(np.asarray(keys).astype(np.int64)),
            "position": int(position),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {"version": int(version), "words": torch.tensor(words, dtype=torch.int64), "gauss": gauss_next},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def restore_random_states(states: Any, path: Path) -> None:
    """Set the global random states from a checkpoint's ``random_states()``; anything else is one error."""
    try:
        torch.set_rng_state(states["torch"])
        numpy_state = states["numpy"]
        keys = numpy_state["keys"].numpy().astype(np.uint32)
        np.random.set_state(
            (
                numpy_state["kind"],
                keys,
                int(numpy_state["position"]),
                int(numpy_state["has_gauss"]),
                float(numpy_state["gauss"]),
            )
        )
        python_state = states["python"]
        words = tuple(int(word) for word in python_state["words"].tolist())
        gauss = python_state["gauss"]
        random.setstate((int(python_state["version"]), words, None if gauss is None else float(gauss)))
        if "cuda" in states and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(states["cuda"])
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError, IndexError) as error:
        raise CheckpointError(
            f"{path}: its random states are damaged ({type(error).__name__}); it cannot be resumed exactly: "
            "restore the run folder, or start a new run"
        ) from None
