"""Simulator speed: 6,000 toy frames (5 internal cameras at the default resolution, one 320x240
depth view) written to a softprop dataset must take 5 minutes or less on the 2-core machine (the
baseline, run in the same process, is one bare open3d ray cast of the same rays per frame: the ratio
says how much the simulator adds to the ray casting that it cannot avoid).

``--preset``: a v2 or v3 preset simulated as a user runs it (``softprop-data simulate --preset X``,
every option at its default, a fresh process from start to exit); a v3 preset must take 15 minutes
or less at full size (issue #26). ``--against REV`` runs the code of that revision (a ``git
worktree``) in alternating rounds on the same machine, checks both write the same fingerprint, and
reports the median speed-up; toy-v2's goal is 3x. A full-size run's fingerprint must be the
published ``leaderboard/presets/X.fingerprint``.

    .venv/bin/python benchmarks/bench_simulate.py [--frames 6000]
    .venv/bin/python benchmarks/bench_simulate.py --preset toy-v2 --against 5351067 [--rounds 2] [--keep DIR]
    .venv/bin/python benchmarks/bench_simulate.py --preset toy-v3 --preset balloon-v3 --preset finger-v3
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from softprop_data._open3d import open3d
from softprop_data.simulate import Simulation, SimulationConfig, simulate
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.render import camera_rays

GOAL_SECONDS_FOR_6000 = 300.0
GOAL_SECONDS_PER_PRESET = 900.0
GOAL_SPEEDUP = 3.0
BENCHMARK_PRESETS = tuple(name for name, preset in PRESETS.items() if preset.generation >= 2)
QUICK_ARGS = ("--frames", "60")  # run_all.py --quick


def bare_ray_casts(simulation: Simulation, frames: int) -> float:
    o3d = open3d()
    rays = [camera_rays(camera.intrinsics, *camera.resolution, camera.pose) for camera in simulation.cameras]
    view = simulation.views[0]
    rays.append(camera_rays(view.intrinsics, *view.resolution, view.extrinsics))
    batch = np.concatenate([np.column_stack([origins, directions]) for origins, directions, _ in rays]).astype(
        np.float32
    )
    tensor = o3d.core.Tensor(batch)
    vertices = o3d.core.Tensor(simulation.body.rest.vertices.astype(np.float32))
    faces = o3d.core.Tensor(simulation.body.rest.faces.astype(np.uint32))
    start = time.perf_counter()
    for _ in range(frames):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(vertices, faces)
        scene.cast_rays(tensor)
    return time.perf_counter() - start


PUBLISHED = Path(__file__).resolve().parents[1] / "leaderboard" / "presets"


@contextlib.contextmanager
def worktree(revision: str) -> Iterator[Path]:
    """A detached ``git worktree`` of ``revision``, removed afterwards: the code before a change, run beside it."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="softprop-against-") as scratch:
        tree = Path(scratch) / "tree"
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "--detach", str(tree), revision],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=False)


def timed_simulate(name: str, scale: float, output: Path, code: Path | None) -> float:
    """``softprop-data simulate --preset NAME`` in a fresh process, start to exit, every option at its default;
    ``code``: run that source tree's package instead of this one's."""
    command = [sys.executable, "-m", "softprop_data.cli", "simulate", "--preset", name, "-o", str(output)]
    command += ["--overwrite", "--json"] + (["--scale", str(scale)] if scale < 1.0 else [])  # output: absolute
    environment = dict(os.environ, SOURCE_DATE_EPOCH="1700000000")
    if code is not None:
        environment["PYTHONPATH"] = str(code)
    folder = code or Path(__file__).resolve().parents[1]  # ``-m`` puts the working folder first on sys.path
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=environment, cwd=folder)
    return time.perf_counter() - start


def fingerprint(path: Path) -> str:
    from softprop_data.format.reader import open_dataset

    with open_dataset(path) as dataset:
        return dataset.fingerprint


def check_published(name: str, scale: float, found: str) -> str:
    """Whether a full-size run's fingerprint is the published one (``leaderboard/presets/NAME.fingerprint``)."""
    published = PUBLISHED / f"{name}.fingerprint"
    if scale < 1.0 or not published.exists():
        return "not checked (scaled run, or no published fingerprint)"
    expected = published.read_text(encoding="utf-8").strip()
    if found != expected:
        raise SystemExit(f"{name}: fingerprint {found} is not the published {expected} ({published})")
    return f"= {published.name}"


def bench_preset(name: str, folder: Path, scale: float, against: str | None, rounds: int) -> dict[str, object]:
    """``softprop-data simulate --preset NAME``, in a fresh process; with ``against``, in alternating runs with the
    code of that revision on the same machine (its frames per second the baseline, the outputs compared)."""
    frames = PRESETS[name].frames_at(scale)
    output = folder / f"{name}.h5"
    if against is None:
        seconds = timed_simulate(name, scale, output, None)
        published = check_published(name, scale, fingerprint(output))
        print(f"{name}: {frames} frames, process start to exit {seconds:.0f} s; fingerprint {published}")
        return {
            "benchmark": f"simulate --preset {name}, end to end (time)",
            "figure": f"{frames} frames in {seconds:.0f} s ({frames / seconds:.1f} frames/s)",
            "baseline": "none (give --against REV)",
            "ratio": None,
            "goal": f"<= {GOAL_SECONDS_PER_PRESET:.0f} s",
            "met": seconds <= GOAL_SECONDS_PER_PRESET,
        }
    before, after = [], []
    with worktree(against) as tree:
        for round_ in range(rounds):
            before.append(timed_simulate(name, scale, folder / f"{name}-before.h5", tree))
            after.append(timed_simulate(name, scale, output, None))
            print(f"{name} round {round_ + 1}: {against} {before[-1]:.1f} s, this tree {after[-1]:.1f} s", flush=True)
    same = fingerprint(output) == fingerprint(folder / f"{name}-before.h5")
    same_bytes = (folder / f"{name}-before.h5").read_bytes() == output.read_bytes()
    published = check_published(name, scale, fingerprint(output))
    speedup = statistics.median(b / a for b, a in zip(before, after, strict=True))
    print(
        f"{name}: {frames} frames; median speed-up {speedup:.2f}x over {against} ({rounds} alternating rounds); "
        f"same fingerprint {same}, same file bytes {same_bytes}; fingerprint {published}"
    )
    if not same:
        raise SystemExit(f"{name}: this tree's fingerprint differs from {against}'s")
    return {
        "benchmark": f"simulate --preset {name}{f' --scale {scale:g}' if scale < 1.0 else ''}, end to end (speed-up)",
        "figure": f"{frames} frames in {statistics.median(after):.0f} s ({frames / statistics.median(after):.1f} "
        f"frames/s); same bytes as {against}: {same_bytes}",
        "baseline": f"the code of {against}, alternating runs: {statistics.median(before):.0f} s",
        "ratio": round(speedup, 2),
        "goal": f">= {GOAL_SPEEDUP:.0f}x frames/s" if name == "toy-v2" else f"<= {GOAL_SECONDS_PER_PRESET:.0f} s",
        "met": speedup >= GOAL_SPEEDUP if name == "toy-v2" else statistics.median(after) <= GOAL_SECONDS_PER_PRESET,
    }


def bench_presets(names: list[str], keep: Path | None, scale: float, against: str | None, rounds: int) -> None:
    with tempfile.TemporaryDirectory() as scratch:
        folder = (keep or Path(scratch)).resolve()
        folder.mkdir(parents=True, exist_ok=True)
        for name in names:
            print("RESULT " + json.dumps(bench_preset(name, folder, scale, against, rounds)), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description="Simulator speed against bare ray casting.")
    parser.add_argument("--frames", type=int, default=6000)
    parser.add_argument("--preset", action="append", choices=BENCHMARK_PRESETS, help="Time a preset instead.")
    parser.add_argument("--scale", type=float, default=1.0, help="With --preset: a scaled version (default: full).")
    parser.add_argument("--against", metavar="REV", help="With --preset: alternate runs with the code of REV.")
    parser.add_argument("--rounds", type=int, default=2, help="With --against: alternating rounds (default 2).")
    parser.add_argument("--keep", type=Path, help="With --preset: keep the datasets in this folder.")
    arguments = parser.parse_args()
    if arguments.preset:
        bench_presets(arguments.preset, arguments.keep, arguments.scale, arguments.against, arguments.rounds)
        return
    config = SimulationConfig("toy", frames=arguments.frames, sessions=4, seed=0)
    simulation = Simulation(config)
    baseline = bare_ray_casts(simulation, min(arguments.frames, 500)) * arguments.frames / min(arguments.frames, 500)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        simulate(config, Path(folder) / "toy.h5")
        seconds = time.perf_counter() - start
    projected = seconds * 6000 / arguments.frames
    print(f"toy frames: {arguments.frames}, 5 cameras {config.image_size[0]}x{config.image_size[1]}, depth 320x240")
    print(f"baseline  bare ray casts           1.00  ({baseline:.1f} s)")
    rate = arguments.frames / seconds
    print(f"simulate  to a softprop dataset    {seconds / baseline:4.2f}  ({seconds:.1f} s, {rate:.1f} frames/s)")
    verdict = "meets" if projected <= GOAL_SECONDS_FOR_6000 else "MISSES"
    print(f"6,000 frames take {projected:.0f} s: {verdict} the {GOAL_SECONDS_FOR_6000:.0f} s goal")
    result = {
        "benchmark": "simulate toy frames to a dataset (time)",
        "figure": f"{arguments.frames} frames in {seconds:.1f} s ({rate:.1f} frames/s; 6,000 in {projected:.0f} s)",
        "baseline": f"bare open3d ray casts of the same rays: {baseline:.1f} s",
        "ratio": round(seconds / baseline, 2),
        "goal": f"6,000 frames in <= {GOAL_SECONDS_FOR_6000:.0f} s",
        "met": projected <= GOAL_SECONDS_FOR_6000,
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
