"""Simulator speed: 6,000 toy frames (5 internal cameras at the default resolution, one 320x240
depth view) written to a softprop dataset must take 5 minutes or less on the 2-core machine; each
v2 preset, simulated at full size as a user runs it (``softprop-data simulate --preset X-v2``, a
process from start to exit), 10 minutes or less (issue #18).

The baseline, run in the same process, is one bare open3d ray cast of the same rays per frame
(cameras x image pixels + the depth view's pixels) on the rest mesh: the ratio says how much the
simulator adds to the ray casting that it cannot avoid.

    .venv/bin/python benchmarks/bench_simulate.py [--frames 6000]
    .venv/bin/python benchmarks/bench_simulate.py --preset balloon-v2 --preset toy-v2 [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from softprop_data._open3d import open3d
from softprop_data.simulate import Simulation, SimulationConfig, simulate
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.render import camera_rays

GOAL_SECONDS_FOR_6000 = 300.0
GOAL_SECONDS_PER_V2_PRESET = 600.0
V2_PRESETS = tuple(name for name, preset in PRESETS.items() if preset.generation == 2)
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


def bench_preset(name: str, folder: Path) -> dict[str, object]:
    """``softprop-data simulate --preset NAME`` at full size, in a fresh process, against bare ray casts."""
    config = PRESETS[name].config()
    frames = config.frames
    sample = min(frames, 200)
    baseline = bare_ray_casts(Simulation(config), sample) * frames / sample
    output = folder / f"{name}.h5"
    command = [sys.executable, "-m", "softprop_data.cli", "simulate", "--preset", name, "-o", str(output), "--json"]
    start = time.perf_counter()
    subprocess.run([*command, "--overwrite"], check=True, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    met = seconds <= GOAL_SECONDS_PER_V2_PRESET
    print(f"{name}: {frames} frames, process start to exit {seconds:.0f} s ({seconds / baseline:.2f}x bare ray casts)")
    return {
        "benchmark": f"simulate --preset {name}, end to end (time)",
        "figure": f"{frames} frames in {seconds:.0f} s ({frames / seconds:.1f} frames/s)",
        "baseline": f"bare open3d ray casts of the same rays: {baseline:.1f} s",
        "ratio": round(seconds / baseline, 2),
        "goal": f"<= {GOAL_SECONDS_PER_V2_PRESET:.0f} s",
        "met": met,
    }


def bench_presets(names: list[str], keep: Path | None) -> None:
    with tempfile.TemporaryDirectory() as scratch:
        folder = keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        for name in names:
            print("RESULT " + json.dumps(bench_preset(name, folder)), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description="Simulator speed against bare ray casting.")
    parser.add_argument("--frames", type=int, default=6000)
    parser.add_argument("--preset", action="append", choices=V2_PRESETS, help="Time a full-size v2 preset instead.")
    parser.add_argument("--keep", type=Path, help="With --preset: keep the datasets in this folder.")
    arguments = parser.parse_args()
    if arguments.preset:
        bench_presets(arguments.preset, arguments.keep)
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
