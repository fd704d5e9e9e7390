"""Scoring cost against frame count, 1k to 100k frames: does it grow linearly?

Synthetic frames, no HDF5: each size runs the scorer's own per-frame path
(``softprop_data.scoring.rows.frame_rows``: chunks of 64 frames, ``score_frames_parallel`` on
``--workers`` threads, the legacy number) and then the reduction ``aggregate_rows`` over all the
rows, as ``score_submission`` does between reading the files and writing results.json. Clouds
have ``--points`` points (1,000 by default, so that 100k frames take minutes), cycled from 40
distinct seeded pairs over 10 sessions; there is no occlusion mask, so the visible pass is not run.
It fits ``time = a + b * frames`` by least squares, to the elapsed time and to the CPU time of the
process (all threads; on a shared machine the cost is the CPU time), and prints R^2 and the cost
per frame at each size; the last line is ``RESULT {json}``: the CPU cost per frame at the largest
size against the smallest (goal: within 1.25x, and R^2 >= 0.99).

``--end-to-end N`` also writes an N-frame dataset (one 8x6 camera, one view of ``--points``
points, no visibility mask), a 1:1 random split and a noisy submission of its test part, and times
``score_submission`` with HDF5 reading and the output folder, locally and on a Dask LocalCluster
of ``--workers`` processes (started before the timing), whose results must be equal. With
``--file-like``, it also opens that dataset through a Python file object, as h5py reads one from
fsspec (an object store URL), and counts the read calls and bytes that opening it, one frame's
cloud and one image cost: each read would be a ranged GET.

    .venv/bin/python benchmarks/bench_scale.py [--sizes 1000,3000,10000,30000,100000] [--points 1000]
        [--end-to-end 4000] [--file-like]
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import os
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

# as `softprop-data score` does: worker threads take whole frames, so OpenMP inside pykdtree stays at one thread
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from softprop_data.scoring.rows import ScoreJob

POOL = 40
SESSIONS = 10
GOAL_RATIO = 1.25
GOAL_R2 = 0.99
QUICK_ARGS = ("--sizes", "500,1000,2000")  # run_all.py --quick
Cloud = npt.NDArray[np.float64]


def make_pool(points: int) -> list[tuple[Cloud, Cloud]]:
    rng = np.random.default_rng(2020)
    pool = []
    for _ in range(POOL):
        gt = rng.normal(scale=80.0, size=(points, 3))
        pool.append((gt + rng.normal(scale=2.0, size=gt.shape), gt))
    return pool


def jobs(pool: list[tuple[Cloud, Cloud]], frames: int) -> Iterator[ScoreJob]:
    from softprop_data.scoring.rows import ScoreJob

    for index in range(frames):
        pred, gt = pool[index % POOL]
        session = f"s{index % SESSIONS:02d}"
        yield ScoreJob(f"{session}/{index:06d}", session, "kinect0", pred, gt)
        # keep=None: no occlusion mask, as for a view recorded without visibility


@dataclass(frozen=True)
class Timing:
    frames: int
    wall_s: float  # elapsed
    cpu_s: float  # CPU time of this process, all threads: the cost, less disturbed by other work on the machine
    aggregate_s: float  # elapsed in aggregate_rows


def score(pool: list[tuple[Cloud, Cloud]], frames: int, workers: int) -> Timing:
    from softprop_data.metrics import DEFAULT_TAUS_MM, aggregate_rows
    from softprop_data.scoring.rows import frame_rows

    wall, cpu = time.perf_counter(), time.process_time()
    rows = [row.columns() for row in frame_rows(jobs(pool, frames), DEFAULT_TAUS_MM, workers)]
    keys = [key for key in rows[0] if key not in ("frame_uid", "session_id", "view")]
    reduction = time.perf_counter()
    summary = aggregate_rows(rows, keys)
    done = time.perf_counter()
    assert summary["hausdorff_mm"]["overall"]["count"] == frames
    return Timing(frames, done - wall, time.process_time() - cpu, done - reduction)


def fit(sizes: list[int], seconds: list[float]) -> tuple[float, float, float]:
    """``a``, ``b`` and R^2 of the least-squares line ``seconds = a + b * frames``."""
    x, y = np.asarray(sizes, dtype=np.float64), np.asarray(seconds, dtype=np.float64)
    b, a = np.polyfit(x, y, 1)
    residual = y - (a + b * x)
    r2 = 1.0 - float(residual @ residual) / float(((y - y.mean()) ** 2).sum())
    return float(a), float(b), r2


def write_inputs(folder: Path, frames: int, points: int) -> tuple[Path, Path, Path]:
    """A dataset of ``frames`` frames, a 1:1 random split of it, and a noisy submission of the test part."""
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
        open_dataset,
    )
    from softprop_data.scoring import SubmissionInfo, SubmissionWriter
    from softprop_data.splits import make_split, write_manifest

    pool = make_pool(points)
    pinhole = np.array([[8.0, 0.0, 4.0], [0.0, 8.0, 3.0], [0.0, 0.0, 1.0]])
    dataset, split, submission = folder / "data.h5", folder / "split.json", folder / "submission.h5"
    header = {
        "body": Body("bench", 200.0, pool[0][1][:50].astype(np.float32)),
        "cameras": [InternalCamera("cam0", pinhole, (8, 6), np.eye(4))],
        "views": [ExternalView("kinect0", pinhole, (8, 6), np.eye(4))],
        "normalization": Normalization(np.zeros(3), 200.0),
        "source": SourceInfo("other", "00" * 32),
    }
    image = np.zeros((6, 8, 3), np.uint8)
    with DatasetWriter(dataset, **header) as writer:  # type: ignore[arg-type]
        for session in range(SESSIONS):
            count = frames // SESSIONS + (session < frames % SESSIONS)
            clouds = ({"kinect0": ViewCloud(pool[index % POOL][1])} for index in range(count))
            session_frames = (
                Frame(10**9 + index * 10**7, {"cam0": image}, cloud) for index, cloud in enumerate(clouds)
            )
            writer.write_session(SessionInfo(f"s{session:02d}", "free"), session_frames)
    sha = write_manifest(make_split(dataset, "random", ratio=(1.0, 1.0), leakage=False), split)
    uids = json.loads(split.read_text())["parts"]["test"]["frame_uids"]
    with open_dataset(dataset) as opened:
        info = SubmissionInfo("noisy", opened.fingerprint, sha)
        with SubmissionWriter(submission, info, ["kinect0"]) as out:
            for position, uid in enumerate(uids):
                out.add(uid, {"kinect0": pool[position % POOL][0]})
    return dataset, split, submission


class CountingReader(io.RawIOBase):
    """A read-only file that counts its reads, standing in for an fsspec file of an object store."""

    def __init__(self, path: Path) -> None:
        self.file = path.open("rb")
        self.reads = 0
        self.bytes = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.file.seek(offset, whence)

    def tell(self) -> int:
        return self.file.tell()

    def readinto(self, buffer: Any) -> int:
        count = self.file.readinto(buffer)
        self.reads += 1
        self.bytes += count
        return count

    def close(self) -> None:
        self.file.close()
        super().close()


def file_like_reads(dataset: Path) -> list[tuple[str, int, int]]:
    """(what, read calls, bytes) of opening ``dataset`` through a file object and reading from its middle."""
    import h5py

    source = CountingReader(dataset)
    counts = []
    file = h5py.File(source, "r")
    try:
        counts.append(("open the file", source.reads, source.bytes))
        sessions = file["sessions"]
        session = sessions[str(sessions.attrs["order"][SESSIONS // 2])]
        middle = len(session["frame_uid"]) // 2
        for what, read in (
            ("one frame's cloud (offsets, then points)", lambda: _cloud(session, middle)),
            ("one frame's image", lambda: session["images/cam0"][middle]),
        ):
            before = (source.reads, source.bytes)
            read()
            counts.append((what, source.reads - before[0], source.bytes - before[1]))
    finally:
        file.close()  # before the file object, which h5py still reads through
        source.close()
    return counts


def _cloud(session: Any, index: int) -> Any:
    start, stop = session["clouds/kinect0/offsets"][index : index + 2]
    return session["clouds/kinect0/points"][start:stop]


def end_to_end(frames: int, points: int, workers: int, file_like: bool) -> list[tuple[str, int, float]]:
    """(scheduler, scored frames, seconds) of score_submission locally and on a LocalCluster."""
    from distributed import Client, LocalCluster

    from softprop_data.scoring.score import score_submission

    timings = []
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        dataset, split, submission = write_inputs(folder, frames, points)
        if file_like:
            print(f"\nread through a file object, {frames}-frame dataset of {dataset.stat().st_size / 1e6:.1f} MB:\n")
            print("| read | read calls | bytes |")
            print("|---|---:|---:|")
            for what, reads, size in file_like_reads(dataset):
                print(f"| {what} | {reads} | {size:,} |")
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                dashboard_address=None,
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster),
        ):
            address = "dask://" + cluster.scheduler_address.removeprefix("tcp://")
            results = []
            for scheduler in ("local", address):
                start = time.perf_counter()
                result = score_submission(
                    dataset, split, submission, folder / f"out-{len(results)}", workers=workers, scheduler=scheduler
                )
                timings.append((scheduler.split(":")[0], int(result.results["frames"]), time.perf_counter() - start))
                results.append({**result.results, "config": {}})
        assert results[0] == results[1], "Dask scoring differs from local scoring"
    return timings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,3000,10000,30000,100000", help="Frame counts, comma-separated.")
    parser.add_argument("--points", type=int, default=1000, help="Points per predicted and ground-truth cloud.")
    parser.add_argument("--workers", type=int, default=2, help="Scoring threads (and Dask worker processes).")
    parser.add_argument("--end-to-end", type=int, default=0, help="Frames of the HDF5 dataset scored both ways.")
    parser.add_argument(
        "--file-like", action="store_true", help="With --end-to-end: count reads through a file object."
    )
    args = parser.parse_args()
    sizes = sorted(int(size) for size in args.sizes.split(","))
    pool = make_pool(args.points)
    score(pool, 2 * POOL, args.workers)  # warm-up: imports, thread start, OpenMP set-up
    timings = [score(pool, frames, args.workers) for frames in sizes]
    wall_fit, cpu_fit = (fit(sizes, [getattr(t, field) for t in timings]) for field in ("wall_s", "cpu_s"))
    print(f"{args.points} points per cloud, {args.workers} threads")
    for name, (a, b, r2) in (("elapsed", wall_fit), ("CPU", cpu_fit)):
        print(f"{name:>7}: time = {a:.3f} s + {b * 1e3:.4f} ms x frames, R^2 = {r2:.5f}")
    print("\n| frames | elapsed (s) | frames/s | CPU (s) | CPU ms per frame | CPU fit (s) | aggregate_rows (s) |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    a, b, r2 = cpu_fit
    for t in timings:
        print(
            f"| {t.frames:,} | {t.wall_s:.2f} | {t.frames / t.wall_s:,.0f} | {t.cpu_s:.2f} | "
            f"{t.cpu_s / t.frames * 1e3:.4f} | {a + b * t.frames:.2f} | {t.aggregate_s:.2f} |"
        )
    baseline, figure = (t.cpu_s / t.frames * 1e3 for t in (timings[0], timings[-1]))
    ratio = figure / baseline
    result = {
        "benchmark": f"scoring cost per frame, {sizes[-1]:,} against {sizes[0]:,} frames",
        "figure": f"{figure:.3f} CPU ms per frame at {sizes[-1]:,} frames; linear fit R^2 {r2:.4f}",
        "baseline": f"{baseline:.3f} CPU ms per frame at {sizes[0]:,} frames",
        "ratio": round(ratio, 3),
        "goal": f"<= {GOAL_RATIO:g} and R^2 >= {GOAL_R2:g}",
        "met": bool(ratio <= GOAL_RATIO and r2 >= GOAL_R2),
    }
    if args.end_to_end:
        timings = end_to_end(args.end_to_end, args.points, args.workers, args.file_like)
        print(f"\nend to end, {args.end_to_end} frames in the dataset, {args.points} points per cloud:\n")
        print("| scheduler | frames scored | time (s) | ms per frame |")
        print("|---|---:|---:|---:|")
        for scheduler, scored, elapsed in timings:
            print(f"| {scheduler} | {scored:,} | {elapsed:.2f} | {elapsed / scored * 1e3:.3f} |")
    print("\nRESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
