"""Conversion speed and memory: a 2,000-frame rosbag2 capture to a softprop dataset.

The baseline, run in the same process, is the least a converter must do: read the bag's image
and depth messages with rosbags, back-project the depth, and write the same images and points
through bare h5py with the same filters. Goals: ``convert`` (no clean-up, so the same arrays)
within 2x of it, and a peak resident memory under 1 GB however long the bag is. ``convert``
with the mapping's capture-geometry clean-up (chroma key, outliers, down-sampling) is timed too.
Conversions run in a child process so that their own peak RSS is measured.

    .venv/bin/python benchmarks/bench_convert.py [--frames 2000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from rosbags.highlevel import AnyReader

from softprop_data.capture.depth import depth_to_points
from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.mapping_writer import write_mapping
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.simulate.geometry import intrinsics_from_fov

GOAL_RATIO = 2.0
GOAL_RSS_MB = 1024.0
QUICK_ARGS = ("--frames", "60")  # run_all.py --quick


def bare_conversion(recording: Path, intrinsics: np.ndarray, output: Path) -> float:
    """Read images and depth with rosbags, back-project, write with bare h5py; return the seconds."""
    start = time.perf_counter()
    with AnyReader([recording]) as reader, h5py.File(output, "w") as file:
        wanted = [c for c in reader.connections if c.topic in ("/cam0/image", "/kinect0/depth")]
        images = points = None
        count = 0
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/cam0/image":
                pixels = np.asarray(message.data, dtype=np.uint8).reshape(message.height, message.width, 3)
                if images is None:
                    images = file.create_dataset(
                        "images",
                        shape=(0, *pixels.shape),
                        maxshape=(None, *pixels.shape),
                        dtype=np.uint8,
                        chunks=(1, *pixels.shape),
                        compression="gzip",
                        compression_opts=4,
                    )
                images.resize(count + 1, axis=0)
                images[count] = pixels
                count += 1
            else:
                depth = np.asarray(message.data, dtype=np.uint8).view(np.uint16).reshape(message.height, message.width)
                cloud = depth_to_points(depth, 1.0, intrinsics).points.astype(np.float32)
                if points is None:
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
                points.resize(points.shape[0] + len(cloud), axis=0)
                points[-len(cloud) :] = cloud
    return time.perf_counter() - start


def timed_convert(arguments: list[str]) -> tuple[float, float]:
    """Seconds and peak RSS (MB) of ``softprop-data convert`` in a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "softprop_data.cli", "convert", *arguments, "--json"], check=True, capture_output=True
    )
    seconds = time.perf_counter() - start
    return seconds, max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser(
        description="Conversion of a rosbag2 capture against a bare rosbags + h5py script."
    )
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--keep", type=Path, help="Folder to keep the capture in (reused when it exists).")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = arguments.keep or Path(scratch)
        capture = folder / f"balloon-{arguments.frames}-rosbag2"
        if not capture.exists():
            simulate(SimulationConfig("balloon", frames=arguments.frames, sessions=1, seed=0), capture, "rosbag2")
        mapping = read_mapping(capture / "mapping.toml")
        plain = capture / "mapping-no-cleanup.toml"
        views = tuple(dataclasses.replace(view, processing=None) for view in mapping.views)
        write_mapping(plain, dataclasses.replace(mapping, views=views))
        intrinsics = intrinsics_from_fov(320, 240, SimulationConfig("balloon").depth_fov_deg)
        baseline = bare_conversion(capture / "s01", intrinsics, Path(scratch) / "bare.h5")
        same, same_rss = timed_convert(
            [str(capture / "s01"), "--mapping", str(plain), "-o", str(Path(scratch) / "plain.h5")]
        )
        cleaned, cleaned_rss = timed_convert([str(capture), "-o", str(Path(scratch) / "cleaned.h5")])
    print(f"rosbag2 capture: {arguments.frames} balloon frames, 1 camera 64x64, depth 320x240 with colour")
    print(f"baseline  rosbags + back-projection + bare h5py     1.00  ({baseline:.1f} s)")
    rows = (("same arrays, no clean-up", same, same_rss), ("with the mapping's clean-up", cleaned, cleaned_rss))
    for label, seconds, rss in rows:
        print(f"convert   {label:<40}  {seconds / baseline:4.2f}  ({seconds:.1f} s, peak RSS {rss:.0f} MB)")
    ratio_ok = "meets" if same / baseline <= GOAL_RATIO else "MISSES"
    memory_ok = "meets" if max(same_rss, cleaned_rss) < GOAL_RSS_MB else "MISSES"
    print(f"time ratio {ratio_ok} the {GOAL_RATIO:g}x goal; memory {memory_ok} the {GOAL_RSS_MB:.0f} MB goal")
    peak = max(same_rss, cleaned_rss)
    result = {
        "benchmark": "convert a rosbag2 capture, no clean-up (time, memory)",
        "figure": f"{arguments.frames} frames in {same:.1f} s, peak RSS {peak:.0f} MB",
        "baseline": f"rosbags + back-projection + bare h5py: {baseline:.1f} s",
        "ratio": round(same / baseline, 2),
        "goal": f"<= {GOAL_RATIO:g}, peak RSS < {GOAL_RSS_MB:.0f} MB",
        "met": same / baseline <= GOAL_RATIO and peak < GOAL_RSS_MB,
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
