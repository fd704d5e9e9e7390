"""Inference speed like the paper's Table II: frames per second at batch 1 against decoded points.

Each size is timed after a warm-up, for at least ``min_seconds``, with the decoder's cached
input-independent term (``cached``) and, for comparison, with the plain formula f(l(g) + c)
computed in full for every frame. One frame is the encoder plus every view's decoder.
On CUDA the clock waits for the device (``torch.cuda.synchronize``) before each reading.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import torch

from softprop_data.models.checkpoint import load_network
from softprop_data.models.decoders import ImprovedFoldingDecoder
from softprop_data.models.network import ShapeNetwork
from softprop_data.models.predict import hardware_name
from softprop_data.models.train import pick_device, prototype_points

__all__ = ["BenchReport", "BenchRow", "bench_network", "bench_run", "time_call"]


@dataclass(frozen=True)
class BenchRow:
    points: int
    hz: float
    ms_per_frame: float
    plain_ms_per_frame: float | None  # the uncached formula, improved decoder only
    speedup: float | None

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


@dataclass(frozen=True)
class BenchReport:
    """A run's network timed at batch 1: its rows, where, and its memory against KNN's."""

    model: str
    views: int
    hardware: str
    rows: list[BenchRow]
    weights: int
    knn_stored_floats: int | None  # None for a run trained before it was recorded

    def to_dict(self) -> dict[str, object]:
        """The JSON of ``softprop-data bench --json``."""
        rows = [row.to_dict() for row in self.rows]
        return {
            "hardware": self.hardware,
            "rows": rows,
            "weights": self.weights,
            "knn_stored_floats": self.knn_stored_floats,
        }


def _synchronise(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(call: Callable[[], object], device: torch.device, warmup: int = 5, min_seconds: float = 1.0) -> float:
    """Median seconds per call, after ``warmup`` calls, over at least ``min_seconds`` (and 5 calls)."""
    for _ in range(warmup):
        call()
    _synchronise(device)
    times: list[float] = []
    deadline = time.perf_counter() + min_seconds
    while len(times) < 5 or time.perf_counter() < deadline:
        started = time.perf_counter()
        call()
        _synchronise(device)
        times.append(time.perf_counter() - started)
    return sorted(times)[len(times) // 2]


def _plain(network: ShapeNetwork, images: torch.Tensor, prototype: torch.Tensor) -> list[torch.Tensor]:
    codes = network.encoder(images)
    outputs = []
    for decoder in network.decoders.values():
        assert isinstance(decoder, ImprovedFoldingDecoder)
        outputs.append(decoder.forward_plain(codes, prototype))
    return outputs


def bench_network(
    network: ShapeNetwork,
    sizes: Sequence[int],
    device: torch.device,
    *,
    body: dict[str, torch.Tensor] | None = None,
    min_seconds: float = 1.0,
    plain: bool = True,
) -> list[BenchRow]:
    """One row per size in ``sizes``: Hz at batch 1 with the cached decoder, and the plain ms."""
    network = network.to(device).eval()
    width, height = network.config.image_size
    images = torch.rand(1, network.config.channels, height, width, device=device)
    improved = all(isinstance(decoder, ImprovedFoldingDecoder) for decoder in network.decoders.values())
    rows = []
    with torch.no_grad():
        for size in sizes:
            prototype = prototype_points(network.config.prototype, size, body).to(device)
            for decoder in network.decoders.values():
                if isinstance(decoder, ImprovedFoldingDecoder):
                    decoder.cache(prototype)
            seconds = time_call(functools.partial(network, images, prototype), device, min_seconds=min_seconds)
            plain_seconds = None
            if plain and improved:
                call = functools.partial(_plain, network, images, prototype)
                plain_seconds = time_call(call, device, min_seconds=min_seconds)
            rows.append(
                BenchRow(
                    points=int(size),
                    hz=1.0 / seconds,
                    ms_per_frame=1000.0 * seconds,
                    plain_ms_per_frame=None if plain_seconds is None else 1000.0 * plain_seconds,
                    speedup=None if plain_seconds is None else plain_seconds / seconds,
                )
            )
    return rows


def bench_run(
    run_dir: str | os.PathLike[str], sizes: Sequence[int], device: str = "auto", min_seconds: float = 1.0
) -> BenchReport:
    """Time the best network of ``run_dir`` on ``device`` at each size in ``sizes`` (``bench_network``)."""
    network, description, body = load_network(run_dir)
    torch_device = pick_device(device)
    rows = bench_network(network, sizes, torch_device, body=body, min_seconds=min_seconds)
    return BenchReport(
        model=network.config.model,
        views=len(network.config.outputs),
        hardware=hardware_name(torch_device),
        rows=rows,
        weights=description["parameters"]["total"],
        knn_stored_floats=description.get("knn_stored_floats"),
    )
