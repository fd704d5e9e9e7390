"""Training speed on the CPU: steps per second, and the share of a step spent outside the network.

Workload (built once, cached under build/bench/train-<preset>-<scale>/): preset toy-v1 at a small
scale (default 0.03: 4 sessions of 52 frames, 156 training frames, of which the first 64 are used),
5 internal cameras of 64x64 (15 channels), one Kinect view with 4,096 points a frame; its official
split. Training as ``softprop-data train`` does it at batch 16, 32x32 images, 1,024 points per view,
the deepsoro network (latent 512), Adam at 1e-4, on the CPU.

For each setup, in the same process: one warm-up epoch (worker start-up, the cache's first reads,
compilation; reported apart), whose batches are kept; then rounds over all setups of whole epochs
in which each step of the real path is paired with an in-memory step, the order alternating:
- **real**: ``make_loader`` (shuffled, seeded) over ``FrameDataset`` (reading, decoding, resizing,
  sampling, normalising, collating) and the step of ``models/loop.py``: the encoder, the per-view
  decoders and the multi-view Chamfer, ``float(loss)`` and its finiteness check, ``zero_grad``,
  ``backward``, ``step``;
- **in memory**: the same step over the kept batch of the same position (tensors in RAM).
The share outside forward/backward/optimiser is 1 - in-memory / real, the median over the rounds
(goal: <= 10%); steps per second are the real path's. Also per real step: the wall time waiting for
the batch, and the main thread's CPU time in it (the loader's cost, much less sensitive than wall
time to whatever else runs on the machine). With
one thread and no workers (``+threads1``) all the work is the main thread's, so the share is taken in
CPU time too, and loader / (loader + compute / 2) bounds it on two idle cores.

Setups: ``before`` (the code before issue #19: no cache, the dense Chamfer differentiated through
its whole distance matrix, one call per view; only the faster collate cannot be turned off),
``after`` (what is kept: the cache, the gathered Chamfer), and each option alone on one of them:
``--options`` lists them, ``--setups`` picks (default: all but the compiled ones, minutes each).
``train()`` itself is timed too (``--end-to-end``): two runs of N1 and N2 steps, whose difference
per step is set against the in-memory step.

    .venv/bin/python benchmarks/bench_train.py [--quick] [--json] [--setups before,after,...]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

QUICK_ARGS = ("--quick",)

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "build" / "bench"
LAYOUT = "1"  # bump when the workload changes (cache key)
BATCH, IMAGE, POINTS = 16, 32, 1024
GOAL = 0.10
PROGRESS = sys.stdout  # stderr with --json, so that stdout holds the JSON object alone


def log(text: str) -> None:
    print(text, file=PROGRESS)


@dataclass(frozen=True)
class Setup:
    """What one measured configuration turns on."""

    name: str
    what: str
    cache: bool = True
    dense_loss: bool = False
    workers: int = 0
    threads: int | None = None
    channels_last: bool = False
    compiled: bool = False
    fused_adam: bool = False


SETUPS = {
    setup.name: setup
    for setup in (
        Setup(
            "before",
            "the code before #19 (but its collate): no cache, dense Chamfer per view",
            cache=False,
            dense_loss=True,
        ),
        Setup("after", "kept: uint8 cache, gathered Chamfer in one call"),
        Setup("before+cache", "before, with the cache only", dense_loss=True),
        Setup("before+loss", "before, with the gathered Chamfer only", cache=False),
        Setup("after+workers1", "after, 1 DataLoader worker", workers=1),
        Setup("after+workers2", "after, 2 DataLoader workers", workers=2),
        Setup("before+workers1", "before, 1 DataLoader worker", cache=False, dense_loss=True, workers=1),
        Setup("after+threads1", "after, torch.set_num_threads(1)", threads=1),
        Setup("before+threads1", "before, torch.set_num_threads(1)", cache=False, dense_loss=True, threads=1),
        Setup("after+channels_last", "after, encoder and images channels_last", channels_last=True),
        Setup("after+compile", "after, torch.compile on the encoder and decoders", compiled=True),
        Setup("after+compile+threads1", "after+compile, torch.set_num_threads(1)", compiled=True, threads=1),
        Setup("after+fused_adam", "after, Adam(fused=True) (train.py's optimiser: record only)", fused_adam=True),
    )
}
QUICK_SETUPS = ("before", "after")
DEFAULT_SETUPS = tuple(name for name in SETUPS if "compile" not in name)  # compiling takes minutes: ask for it


@dataclass
class Pair:
    """One real step and its in-memory twin: wall and main-thread CPU seconds."""

    real: float
    memory: float
    fetch: float  # the real step's wait for its batch
    real_cpu: float
    memory_cpu: float
    fetch_cpu: float


@dataclass
class Measured:
    setup: Setup
    warmup_seconds: float = 0.0
    warmup_steps: int = 0
    rounds: list[list[Pair]] = field(default_factory=list)
    error: str | None = None

    def summary(self) -> dict[str, Any]:
        if self.error is not None or not self.rounds:
            return {"setup": self.setup.name, "what": self.setup.what, "error": self.error}
        pairs = [pair for pairs in self.rounds for pair in pairs]

        def total(name: str, of: list[Pair] = pairs) -> float:
            return sum(getattr(pair, name) for pair in of)

        rounds = [1.0 - total("memory", one) / total("real", one) for one in self.rounds]
        single = self.setup.threads == 1 and self.setup.workers == 0  # all the work in the main thread
        loader_cpu = total("fetch_cpu") / len(pairs)
        compute_cpu = total("memory_cpu") / len(pairs)
        return {
            "setup": self.setup.name,
            "what": self.setup.what,
            "steps": len(pairs),
            "steps_per_second": len(pairs) / total("real"),
            "real_ms_per_step": 1000 * total("real") / len(pairs),
            "memory_ms_per_step": 1000 * total("memory") / len(pairs),
            # the median over rounds: one round disturbed by another process does not set the figure
            "outside_share": statistics.median(rounds),
            "outside_share_rounds": rounds,
            "outside_share_all_steps": 1.0 - total("memory") / total("real"),
            "waiting_share": total("fetch") / total("real"),
            "loader_cpu_ms_per_step": 1000 * loader_cpu,
            # with one thread and no workers the main thread does all the work: CPU time, whatever the load
            "cpu_outside_share": 1.0 - total("memory_cpu") / total("real_cpu") if single else None,
            "compute_cpu_ms_per_step": 1000 * compute_cpu if single else None,
            # on two idle cores, two threads at best halve the one-thread compute: the share is at most this
            "idle_two_core_share_bound": loader_cpu / (loader_cpu + compute_cpu / 2) if single else None,
            "warmup_epoch_seconds": self.warmup_seconds,
            "warmup_ms_per_step": 1000 * self.warmup_seconds / max(self.warmup_steps, 1),
        }


# -- the workload --------------------------------------------------------------------------------


def workload(preset: str, scale: float) -> tuple[Path, Path]:
    """The dataset and its official split, simulated once and cached."""
    folder = CACHE / f"train-v{LAYOUT}-{preset}-{scale:g}"
    dataset, split = folder / "data.h5", folder / "split.json"
    if split.exists():
        return dataset, split
    from softprop_data.simulate import simulate
    from softprop_data.simulate.presets import get_preset
    from softprop_data.splits import official_split

    CACHE.mkdir(parents=True, exist_ok=True)
    temporary = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=CACHE))
    started = time.perf_counter()
    try:
        simulate(get_preset(preset).config(scale), temporary / "data.h5")
        official_split(temporary / "data.h5", preset, temporary / "split.json")
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    shutil.rmtree(folder, ignore_errors=True)
    temporary.rename(folder)
    log(f"built the workload in {time.perf_counter() - started:.0f} s: {folder}")
    return dataset, split


# -- one setup's training pieces -----------------------------------------------------------------


class Trainer:
    """One setup: its dataset, loader, network and optimiser, and the training step of models/loop.py."""

    def __init__(self, setup: Setup, dataset: Path, split: Path, frames: int | None) -> None:
        import torch

        from softprop_data.models.data import FrameDataset, make_loader
        from softprop_data.models.loss import dense_multiview_chamfer, multiview_chamfer
        from softprop_data.models.network import ModelConfig, ShapeNetwork
        from softprop_data.models.prototypes import make_prototype

        self.setup = setup
        options: dict[str, Any] = {"image_size": (IMAGE, IMAGE), "points_per_view": POINTS, "seed": 0}
        if not setup.cache:
            options["cache_bytes"] = 0
        data = FrameDataset.from_split(dataset, split, "train", **options)
        if frames is not None and frames < len(data):
            data = FrameDataset(dataset, data.frame_uids[:frames], **options)
        self.data = data
        self.loader = make_loader(data, batch_size=BATCH, shuffle=True, workers=setup.workers, seed=0)
        torch.manual_seed(0)
        config = ModelConfig("deepsoro", tuple(data.views), data.channels, image_size=(IMAGE, IMAGE))
        self.network = ShapeNetwork(config)
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=1e-4, fused=True if setup.fused_adam else None)
        self.prototype = torch.from_numpy(make_prototype("grid", POINTS))
        self.loss_function = dense_multiview_chamfer if setup.dense_loss else multiview_chamfer
        self.encoder: Callable[[Any], Any] = self.network.encoder
        self.decoders: dict[str, Callable[[Any, Any], Any]] = {view: self.network.decoder(view) for view in data.views}
        if setup.channels_last:
            self.network.encoder.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        if setup.compiled:
            self.encoder = torch.compile(self.network.encoder)
            self.decoders = {view: torch.compile(decoder) for view, decoder in self.decoders.items()}
        self.epoch = 0
        self.batches: list[dict[str, Any]] = []

    @contextlib.contextmanager
    def threads(self) -> Iterator[None]:
        import torch

        before = torch.get_num_threads()
        if self.setup.threads is not None:
            torch.set_num_threads(self.setup.threads)
        try:
            yield
        finally:
            torch.set_num_threads(before)

    def step(self, batch: dict[str, Any]) -> float:
        """models/loop.py's step: the loss, its value checked, zero_grad, backward, step."""
        import torch

        images = batch["images"]
        if self.setup.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        codes = self.encoder(images)
        loss = self.loss_function(
            codes,
            lambda view, subset: self.decoders[view](subset, self.prototype),
            batch["clouds"],
            batch["lengths"],
            batch["present"],
            self.network.config.views,
        )
        value = float(loss.detach())
        if not math.isfinite(value):
            raise RuntimeError(f"{self.setup.name}: the loss diverged ({value})")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return value

    def warm_up(self) -> tuple[float, int]:
        """One epoch from the loader, its batches kept for the in-memory steps; seconds and steps."""
        self.epoch += 1
        self.data.set_epoch(self.epoch)
        started = time.perf_counter()
        with self.threads():
            for batch in self.loader:
                self.step(batch)
                self.batches.append(batch)
        return time.perf_counter() - started, len(self.batches)

    def paired_epoch(self, first_memory: bool) -> list[Pair]:
        """One epoch from the loader, each step paired with the same step over a batch kept in memory
        (the one at the same position in the warm-up epoch), timed in wall and main-thread CPU seconds.
        The order within a pair alternates (the second step of a pair runs a few % faster, on warm caches)."""
        self.epoch += 1
        self.data.set_epoch(self.epoch)
        pairs = []
        with self.threads():
            iterator = iter(self.loader)
            for position, stored in enumerate(self.batches):
                memory_first = (position % 2 == 1) != first_memory
                if memory_first:
                    memory, memory_cpu = self._timed(stored)
                started, started_cpu = time.perf_counter(), time.thread_time()
                batch = next(iterator)
                fetched, fetched_cpu = time.perf_counter(), time.thread_time()
                self.step(batch)
                real, real_cpu = time.perf_counter() - started, time.thread_time() - started_cpu
                if not memory_first:
                    memory, memory_cpu = self._timed(stored)
                pairs.append(Pair(real, memory, fetched - started, real_cpu, memory_cpu, fetched_cpu - started_cpu))
            if next(iterator, None) is not None:
                raise RuntimeError(f"{self.setup.name}: the loader gave more batches than its first epoch")
        return pairs

    def _timed(self, batch: dict[str, Any]) -> tuple[float, float]:
        started, started_cpu = time.perf_counter(), time.thread_time()
        self.step(batch)
        return time.perf_counter() - started, time.thread_time() - started_cpu


def measure(setups: list[Setup], dataset: Path, split: Path, frames: int | None, rounds: int) -> list[Measured]:
    """Warm each setup up for an epoch, then ``rounds`` rounds over all setups of paired real and in-memory steps."""
    trainers: dict[str, Trainer] = {}
    results = {setup.name: Measured(setup) for setup in setups}
    for setup in setups:
        try:
            trainer = Trainer(setup, dataset, split, frames)
            results[setup.name].warmup_seconds, results[setup.name].warmup_steps = trainer.warm_up()
            trainers[setup.name] = trainer
        except Exception as error:  # an option this torch build cannot run (compile) is reported, not fatal
            results[setup.name].error = f"{type(error).__name__}: {str(error).splitlines()[0][:200]}"
            log(f"{setup.name}: failed: {results[setup.name].error}")
            continue
        log(
            f"{setup.name}: warm-up epoch {results[setup.name].warmup_seconds:.1f} s "
            f"({results[setup.name].warmup_steps} steps)",
        )
    if any(trainer.setup.workers > 0 for trainer in trainers.values()):
        # forking workers made every page of the other setups copy-on-write: an uncounted epoch each copies them
        # once, which would otherwise fall on the first counted round (15-20% on its real steps)
        for trainer in trainers.values():
            trainer.paired_epoch(first_memory=False)
        log("settling epoch done (workers were forked)")
    for round_index in range(rounds):
        for name, trainer in trainers.items():
            pairs = trainer.paired_epoch(first_memory=round_index % 2 == 1)
            results[name].rounds.append(pairs)
            real, memory = sum(pair.real for pair in pairs), sum(pair.memory for pair in pairs)
            fetch, fetch_cpu = sum(pair.fetch for pair in pairs), sum(pair.fetch_cpu for pair in pairs)
            log(
                f"round {round_index + 1}/{rounds} {name}: real {1000 * real / len(pairs):.0f} ms/step, "
                f"in memory {1000 * memory / len(pairs):.0f} ms/step, outside {100 * (1 - memory / real):.1f}% "
                f"(waiting for batches {100 * fetch / real:.1f}%, loader {1000 * fetch_cpu / len(pairs):.1f} ms CPU)"
            )
    for trainer in trainers.values():
        trainer.data.close()
    return [results[setup.name] for setup in setups]


def end_to_end(dataset: Path, split: Path, short: int, long: int, memory_step: float | None) -> dict[str, Any]:
    """``train()`` for ``short`` and ``long`` steps (same seed, one evaluation and checkpoint at the end of each),
    after an uncounted run of ``short`` steps that pays the one-time costs (imports, first reads); the
    difference per step, against the in-memory step."""
    from softprop_data.models import TrainConfig, train

    timings = []
    with tempfile.TemporaryDirectory(prefix="bench-train-") as folder:
        for run, steps in enumerate((short, short, long)):
            try:
                config = TrainConfig(
                    image_size=(IMAGE, IMAGE),
                    points=POINTS,
                    device="cpu",
                    steps=steps,
                    eval_every=steps,
                    checkpoint_every=steps,
                )
                started = time.perf_counter()
                train(dataset, split, Path(folder) / f"run-{run}", config)
                timings.append(time.perf_counter() - started)
            except Exception as error:  # train.py is another's; its API may be mid-change
                return {"error": f"{type(error).__name__}: {str(error).splitlines()[0][:200]}"}
    per_step = (timings[2] - timings[1]) / (long - short)
    result: dict[str, Any] = {"steps": [short, long], "seconds": timings[1:], "first_run_seconds": timings[0]}
    result["ms_per_step"] = 1000 * per_step
    if memory_step is not None:
        result["outside_share"] = 1.0 - memory_step / per_step
    return result


# -- the report ----------------------------------------------------------------------------------


def machine_state() -> dict[str, Any]:
    import torch
    from run_all import cpu_model_and_cores  # benchmarks/ is the script's own folder, first on sys.path

    model, cores = cpu_model_and_cores()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {
        "cpu": model,
        "cores": cores,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "load_average": [round(value, 2) for value in load],
    }


def results_lines(summaries: dict[str, dict[str, Any]], frames: int, preset: str) -> list[dict[str, Any]]:
    """The RESULT lines: the share outside the network (wall, and CPU time with one thread), and the speed-up."""

    def usable(name: str) -> dict[str, Any] | None:
        summary = summaries.get(name)
        return summary if summary is not None and "error" not in summary else None

    lines = []
    after, before, single = usable("after"), usable("before"), usable("after+threads1")
    shape = f"batch {BATCH}, {IMAGE}x{IMAGE}, {POINTS:,} points, {preset}, CPU"
    if after is not None:
        share = after["outside_share"]
        rounds = ", ".join(f"{100 * value:.0f}" for value in after["outside_share_rounds"])
        lines.append(
            {
                "benchmark": f"training step ({shape}), 2 threads: share outside forward/backward/optimiser, wall",
                "figure": f"{100 * share:.1f}% (rounds {rounds}%) of {after['real_ms_per_step']:.0f} ms/step "
                f"({after['steps_per_second']:.2f} steps/s, {frames} frames); waiting for batches "
                f"{100 * after['waiting_share']:.1f}%",
                "baseline": f"same steps over in-memory batches: {after['memory_ms_per_step']:.0f} ms/step",
                "ratio": round(share, 3),
                "goal": f"<= {GOAL}",
                "met": share <= GOAL,
            }
        )
    if single is not None:
        share = single["cpu_outside_share"]
        lines.append(
            {
                "benchmark": f"training step ({shape}), 1 thread: share outside, main-thread CPU time",
                "figure": f"{100 * share:.1f}%: loader {single['loader_cpu_ms_per_step']:.1f} ms CPU a step; "
                f"on 2 idle cores at most {100 * single['idle_two_core_share_bound']:.1f}%",
                "baseline": f"same steps in memory: {single['compute_cpu_ms_per_step']:.0f} ms CPU",
                "ratio": round(share, 3),
                "goal": f"<= {GOAL}",
                "met": share <= GOAL,
            }
        )
    if after is not None and before is not None:
        speed = after["steps_per_second"] / before["steps_per_second"]
        lines.append(
            {
                "benchmark": f"training steps/s ({shape}), 2 threads, after #19 against before",
                "figure": f"{after['steps_per_second']:.2f} steps/s; loader {after['loader_cpu_ms_per_step']:.1f} ms "
                "CPU a step",
                "baseline": f"before (no cache, dense Chamfer): {before['steps_per_second']:.2f} steps/s, "
                f"loader {before['loader_cpu_ms_per_step']:.1f} ms CPU a step, "
                f"{100 * before['outside_share']:.1f}% outside",
                "ratio": round(speed, 2),
                "goal": "record only (> 1: faster)",
                "met": True,
            }
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="Setups before and after, 32 frames, 2 rounds.")
    parser.add_argument("--setups", help=f"Comma-separated, from: {', '.join(SETUPS)} (default: all but compile).")
    parser.add_argument("--options", action="store_true", help="List the setups and exit.")
    parser.add_argument("--preset", default="toy-v1")
    parser.add_argument("--scale", type=float, default=0.03)
    parser.add_argument("--frames", type=int, help="Use the first N training frames (default 64; --quick 32).")
    parser.add_argument("--rounds", type=int, help="Rounds of paired real and in-memory epochs (default 4; --quick 2).")
    parser.add_argument(
        "--end-to-end", default=None, help="train() for N1,N2 steps (default 4,14; --quick: off; 0 for off)."
    )
    parser.add_argument("--json", action="store_true", help="Print one JSON object instead of the report.")
    options = parser.parse_args()
    global PROGRESS
    PROGRESS = sys.stderr if options.json else sys.stdout
    if options.options:
        for setup in SETUPS.values():
            print(f"{setup.name:<22} {setup.what}")
        return 0
    names = options.setups.split(",") if options.setups else list(QUICK_SETUPS if options.quick else DEFAULT_SETUPS)
    unknown = [name for name in names if name not in SETUPS]
    if unknown:
        parser.error(f"unknown setups {unknown}; see --options")
    frames = options.frames if options.frames is not None else (32 if options.quick else 64)
    rounds = options.rounds or (2 if options.quick else 4)
    end = options.end_to_end if options.end_to_end is not None else ("0" if options.quick else "4,14")
    machine_before = machine_state()
    dataset, split = workload(options.preset, options.scale)
    measured = measure([SETUPS[name] for name in names], dataset, split, frames, rounds)
    summaries = {result.setup.name: result.summary() for result in measured}
    used = min(frames, _train_frames(split)) if frames is not None else _train_frames(split)
    report: dict[str, Any] = {
        "workload": {"preset": options.preset, "scale": options.scale, "training_frames": used, "rounds": rounds},
        "machine_before": machine_before,
        "setups": list(summaries.values()),
    }
    if end != "0":
        short, long = (int(value) for value in end.split(","))
        after = summaries.get("after", {})
        report["train_end_to_end"] = end_to_end(dataset, split, short, long, _seconds(after.get("memory_ms_per_step")))
    report["machine_after"] = machine_state()
    lines = results_lines(summaries, used, options.preset)
    report["results"] = lines
    if options.json:
        print(json.dumps(report, indent=2))
        return 0
    print_report(report)
    for line in lines:
        print("RESULT " + json.dumps(line))
    return 0


def _seconds(milliseconds: float | None) -> float | None:
    return None if milliseconds is None else milliseconds / 1000


def _train_frames(split: Path) -> int:
    from softprop_data.splits import read_manifest

    return len(read_manifest(split).part("train").frame_uids)


def print_report(report: dict[str, Any]) -> None:
    state = report["machine_before"]
    print(
        f"\n{state['cpu']}, {state['cores']} cores, torch {state['torch']} ({state['torch_threads']} threads); "
        f"load average {state['load_average']} before, {report['machine_after']['load_average']} after"
    )
    workload_ = report["workload"]
    print(
        f"{workload_['preset']} at scale {workload_['scale']:g}: {workload_['training_frames']} training frames, "
        f"{workload_['rounds']} rounds\n"
    )
    print(
        f"{'setup':<20} {'steps/s':>7} {'real ms':>8} {'memory ms':>9} {'outside':>8} {'waiting':>8} "
        f"{'loader CPU ms':>13} {'CPU outside':>11} {'warm-up s':>9}"
    )
    for summary in report["setups"]:
        if "error" in summary:
            print(f"{summary['setup']:<20} failed: {summary['error']}")
            continue
        cpu = summary["cpu_outside_share"]
        print(
            f"{summary['setup']:<20} {summary['steps_per_second']:>7.2f} {summary['real_ms_per_step']:>8.0f} "
            f"{summary['memory_ms_per_step']:>9.0f} {100 * summary['outside_share']:>7.1f}% "
            f"{100 * summary['waiting_share']:>7.1f}% {summary['loader_cpu_ms_per_step']:>13.1f} "
            f"{'' if cpu is None else f'{100 * cpu:.1f}%':>11} {summary['warmup_epoch_seconds']:>9.1f}"
        )
    end = report.get("train_end_to_end")
    if end is not None:
        if "error" in end:
            print(f"\ntrain() end to end: failed: {end['error']}")
        else:
            share = end.get("outside_share")
            print(
                f"\ntrain() end to end: {end['steps'][0]} steps in {end['seconds'][0]:.1f} s, {end['steps'][1]} in "
                f"{end['seconds'][1]:.1f} s: {end['ms_per_step']:.0f} ms a step"
                + ("" if share is None else f", {100 * share:.1f}% outside the in-memory step of 'after'")
            )
    print()


if __name__ == "__main__":
    sys.exit(main())
