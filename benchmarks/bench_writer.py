"""DatasetWriter throughput against plain h5py writing the same arrays, in the same process.

The writer checks every record, hashes the fingerprint and batches small columns; this
measures what that costs over the bare HDF5 writes it performs. Prints ratios (lower is
better, 1.0 = as fast as bare h5py), since absolute times on a shared machine are noise.

    .venv/bin/python benchmarks/bench_writer.py [--frames 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from softprop_data.format import (
    Body,
    DatasetWriter,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    SessionInfo,
    SourceInfo,
    ViewCloud,
)

WIDTH, HEIGHT, CAMERAS, POINTS = 128, 128, 5, 5000
GOAL_RAW_RATIO = 1.5
QUICK_ARGS = ("--frames", "30", "--repeats", "1")  # run_all.py --quick


def make_frames(count: int) -> list[Frame]:
    rng = np.random.default_rng(0)
    pattern = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    frames = []
    for index in range(count):
        images = {f"cam{c}": np.roll(pattern, index + c, axis=1) for c in range(CAMERAS)}
        points = rng.normal(scale=100.0, size=(POINTS, 3)).astype(np.float32)
        frames.append(Frame(time_ns=index * 33_000_000, images=images, clouds={"kinect0": ViewCloud(points)}))
    return frames


def write_with_softprop(path: Path, frames: list[Frame], encoding: str) -> None:
    intrinsics = np.array([[WIDTH, 0, WIDTH / 2], [0, WIDTH, HEIGHT / 2], [0, 0, 1.0]])
    cameras = [InternalCamera(f"cam{c}", intrinsics, (WIDTH, HEIGHT), np.eye(4)) for c in range(CAMERAS)]
    views = [ExternalView("kinect0", intrinsics, (WIDTH, HEIGHT), np.eye(4))]
    body = Body("bench", 250.0, np.zeros((10, 3), np.float32))
    with DatasetWriter(
        path,
        body=body,
        cameras=cameras,
        views=views,
        normalization=Normalization(np.zeros(3), 150.0),
        source=SourceInfo("other", "0" * 64),
        overwrite=True,
        image_encoding=encoding,  # type: ignore[arg-type]
    ) as writer:
        writer.write_session(SessionInfo("s01", "free"), frames)


def write_with_h5py(path: Path, frames: list[Frame]) -> None:
    """The same raw layout (gzip images one frame per chunk, shuffled gzip points), no checks."""
    with h5py.File(path, "w") as file:
        for camera in frames[0].images:
            dataset = file.create_dataset(
                f"images/{camera}",
                shape=(len(frames), HEIGHT, WIDTH, 3),
                dtype=np.uint8,
                chunks=(1, HEIGHT, WIDTH, 3),
                compression="gzip",
                compression_opts=4,
            )
            for index, frame in enumerate(frames):
                dataset[index] = frame.images[camera]
        points = np.concatenate([frame.clouds["kinect0"].points for frame in frames])
        file.create_dataset(
            "points", data=points, chunks=(32768, 3), compression="gzip", compression_opts=4, shuffle=True
        )
        file.create_dataset("time_ns", data=[frame.time_ns for frame in frames])


def best_of(repeats: int, action: Callable[[], object]) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    arguments = parser.parse_args()
    frames = make_frames(arguments.frames)
    with tempfile.TemporaryDirectory() as folder:
        base = Path(folder)
        baseline = best_of(arguments.repeats, lambda: write_with_h5py(base / "bare.h5", frames))
        print(f"frames: {arguments.frames}, {CAMERAS} cameras {WIDTH}x{HEIGHT}, {POINTS} points per frame")
        print(f"baseline  bare h5py, same layout       1.00  ({arguments.frames / baseline:.0f} frames/s)")
        ratios = {}
        for encoding in ("raw", "png", "jpeg"):
            seconds = best_of(
                arguments.repeats, functools.partial(write_with_softprop, base / f"{encoding}.h5", frames, encoding)
            )
            size = (base / f"{encoding}.h5").stat().st_size / (base / "bare.h5").stat().st_size
            ratios[encoding] = seconds / baseline
            print(f"softprop  DatasetWriter {encoding:<5}          {seconds / baseline:4.2f}  (file size x{size:.2f})")
    result = {
        "benchmark": "DatasetWriter, raw images (time)",
        "figure": f"{arguments.frames / (ratios['raw'] * baseline):.0f} frames/s",
        "baseline": f"bare h5py, same layout: {arguments.frames / baseline:.0f} frames/s",
        "ratio": round(ratios["raw"], 2),
        "goal": f"<= {GOAL_RAW_RATIO}",
        "met": ratios["raw"] <= GOAL_RAW_RATIO,
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
