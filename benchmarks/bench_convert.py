"""Conversion speed and memory: a 2,000-frame rosbag2 capture to a softprop dataset.

Goals: within 2x the time of writing the same arrays through bare h5py (measured in the same
run), and a peak resident memory under 1 GB however long the bag is. The conversion runs in a
child process so that its own peak RSS is measured (``getrusage(RUSAGE_CHILDREN)``).

    .venv/bin/python benchmarks/bench_convert.py [--frames 2000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from softprop_data.format import open_dataset
from softprop_data.simulate import SimulationConfig, simulate

GOAL_RATIO = 2.0
GOAL_RSS_MB = 1024.0


def bare_h5py(dataset_path: Path, output: Path) -> float:
    """Write the converted dataset's arrays again with plain h5py (same filters, chunks and batching).

    Frames are read one at a time, untimed; only the writes count.
    """
    seconds = 0.0
    with open_dataset(dataset_path) as dataset, h5py.File(output, "w") as file:
        count = len(dataset)
        images = {
            name: file.create_dataset(
                f"images/{name}",
                shape=(count, camera.resolution[1], camera.resolution[0], 3),
                dtype=np.uint8,
                chunks=(1, camera.resolution[1], camera.resolution[0], 3),
                compression="gzip",
                compression_opts=4,
            )
            for name, camera in dataset.cameras.items()
        }
        points = file.create_dataset(
            "points",
            shape=(0, 3),
            maxshape=(None, 3),
            dtype=np.float32,
            chunks=(32768, 3),
            compression="gzip",
            compression_opts=4,
            shuffle=True,
        )
        for index in range(count):
            pictures, cloud = dataset.images(index), dataset.cloud("kinect0", index)
            start = time.perf_counter()
            for name, picture in pictures.items():
                images[name][index] = picture
            if cloud is not None:
                points.resize(points.shape[0] + len(cloud), axis=0)
                points[-len(cloud) :] = cloud
            seconds += time.perf_counter() - start
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description="Conversion of a rosbag2 capture against bare h5py.")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--keep", type=Path, help="Folder to keep the capture in (reused when it exists).")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = arguments.keep or Path(scratch)
        capture = folder / f"balloon-{arguments.frames}-rosbag2"
        if not capture.exists():
            config = SimulationConfig("balloon", frames=arguments.frames, sessions=1, seed=0)
            simulate(config, capture, "rosbag2")
        output = Path(scratch) / "converted.h5"
        command = [sys.executable, "-m", "softprop_data.cli", "convert", str(capture), "-o", str(output), "--json"]
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        seconds = time.perf_counter() - start
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        baseline = bare_h5py(output, Path(scratch) / "bare.h5")
    print(f"rosbag2 capture: {arguments.frames} balloon frames, 1 camera 64x64, depth 320x240")
    print(f"baseline  bare h5py writing the same arrays   1.00  ({baseline:.1f} s)")
    print(f"convert   (child process, incl. start-up)     {seconds / baseline:4.2f}  ({seconds:.1f} s)")
    print(f"peak RSS of the conversion: {peak_mb:.0f} MB (goal < {GOAL_RSS_MB:.0f} MB)")
    ratio_ok = "meets" if seconds / baseline <= GOAL_RATIO else "MISSES"
    memory_ok = "meets" if peak_mb < GOAL_RSS_MB else "MISSES"
    print(f"time ratio {ratio_ok} the {GOAL_RATIO:g}x goal; memory {memory_ok} its goal")


if __name__ == "__main__":
    main()
