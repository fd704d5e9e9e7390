"""`softprop-data score` end to end against (a) a scipy cKDTree loop and (b) the bare pykdtree recipe.

Workload (built once, cached under build/bench/ by its arguments): a softprop dataset of 1,230 test
frames (default) with one 320x240 view, a deformed ellipsoid (~250 mm) seen from 600 mm: per frame
about 4,000 ground-truth points on the visible side with Kinect-like depth noise and a few flying
pixels, pixel classes (body, background and a hand-like occluder disk whose points are removed), a
body pose turning up to ~26 degrees; the same dataset again with the noiseless truth (vertices over
/body/rest_shape and rest_faces) for the floor; a session split whose test part is those frames; a
per-view submission of 10,000 points per frame (the side of the truth surface facing the view, a
little past the silhouette and behind the hand too, sampled by area, plus 1 mm noise).

Timed, each as a subprocess from start to exit (interpreter start-up and imports included):
- `softprop-data score --workers 2`, every default metric, on the dataset without truth, then with
  truth (the floor on; its cost is results.json floor.seconds and the wall difference);
- (b) RECIPE with pykdtree: 2 threads taking whole frames, OMP_NUM_THREADS=1 before import, h5py
  bulk reads of the same two files, both directions per frame in float64, the mean Hausdorff;
- (a) RECIPE with scipy's cKDTree, one frame at a time.
In process, on the same arrays read beforehand: `score_frames_parallel` (the old benchmark's
figure) against (b)'s in-memory compute time. The recipes' mean Hausdorff must equal score's.

    .venv/bin/python benchmarks/bench_score.py [--frames 1230] [--rounds 1] [--profile]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # as `score` does: threads take whole frames

import numpy as np
import numpy.typing as npt

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "build" / "bench"
VIEW = "kinect0"
WIDTH, HEIGHT = 320, 240
FOCAL, DISTANCE_MM = 300.0, 600.0
TRAIN_FRAMES = 4
QUICK_ARGS = ("--frames", "150")  # run_all.py --quick
LAYOUT = "2"  # bump when the workload changes (cache key)

# The bare recipe, standalone: argv = kind (pykdtree | scipy), dataset, submission, view, workers.
RECIPE = r"""
import os, sys, time, json
os.environ["OMP_NUM_THREADS"] = "1"
import numpy as np, h5py
from concurrent.futures import ThreadPoolExecutor
kind, dataset, submission, view, workers = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
if kind == "pykdtree":
    from pykdtree.kdtree import KDTree
    def nearest(ref, query): return np.sqrt(KDTree(ref).query(query, sqr_dists=True)[0])
else:
    from scipy.spatial import cKDTree
    def nearest(ref, query): return cKDTree(ref).query(query)[0]
with h5py.File(submission, "r") as sub:
    uids = [uid.decode() for uid in sub["frame_uid"][()]]
    pred_points, pred_offsets = sub[f"views/{view}/points"][()], sub[f"views/{view}/offsets"][()]
gt = {}
with h5py.File(dataset, "r") as data:
    for session in sorted({uid.split("/")[0] for uid in uids}):
        group = data[f"sessions/{session}/clouds/{view}"]
        gt[session] = (group["points"][()], group["offsets"][()])
def frame(i):
    session, local = uids[i].split("/")
    points, offsets = gt[session]
    g = points[offsets[int(local)] : offsets[int(local) + 1]].astype(np.float64)
    p = pred_points[pred_offsets[i] : pred_offsets[i + 1]].astype(np.float64)
    return max(nearest(g, p).max(), nearest(p, g).max())
start = time.perf_counter()
if kind == "pykdtree":
    with ThreadPoolExecutor(workers) as pool: hausdorff = list(pool.map(frame, range(len(uids))))
else:
    hausdorff = [frame(i) for i in range(len(uids))]
seconds = time.perf_counter() - start
print(json.dumps({"compute_seconds": seconds, "mean_hausdorff_mm": float(np.mean(hausdorff)), "frames": len(uids)}))
"""


# -- the workload -------------------------------------------------------------------------------------------


def icosphere(level: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    t = (1.0 + 5.0**0.5) / 2.0
    vertices = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t)]
    vertices += [(0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    points = [np.array(vertex, float) / np.linalg.norm(vertex) for vertex in vertices]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2)]
    faces += [(10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5)]
    faces += [(2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    middle: dict[tuple[int, int], int] = {}  # edge -> its midpoint's index (edges of every level)

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in middle:
            point = points[a] + points[b]
            points.append(point / np.linalg.norm(point))
            middle[key] = len(points) - 1
        return middle[key]

    for _ in range(level):
        refined = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            refined += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = refined
    return np.array(points), np.array(faces, dtype=np.int64)


def deformed(unit: npt.NDArray[np.float64], index: int) -> npt.NDArray[np.float64]:
    """The body surface of frame ``index``: an ellipsoid of 250 x 200 x 170 mm with smooth travelling bumps."""
    phase = 2.0 * math.pi * index / 97.0
    x, y, z = unit[:, 0], unit[:, 1], unit[:, 2]
    factor = 1.0 + 0.06 * np.sin(3.0 * x + phase) * np.cos(2.0 * y - 0.5 * phase) + 0.04 * np.sin(2.0 * z + 1.3 * phase)
    surface: npt.NDArray[np.float64] = unit * np.array([125.0, 100.0, 85.0]) * factor[:, None]
    return surface


def pose(index: int) -> npt.NDArray[np.float64]:
    """T_world_body: turning up to ~26 degrees about y, a little about x, drifting a few mm."""
    yaw, pitch = 0.45 * math.sin(2.0 * math.pi * index / 300.0), 0.15 * math.sin(2.0 * math.pi * index / 170.0)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    matrix = np.eye(4)
    matrix[:3, :3] = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    matrix[:3, 3] = [10.0 * math.sin(index / 50.0), 5.0 * math.cos(index / 40.0), 0.0]
    return matrix


def sample_with_faces(
    vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64], count: int, rng: np.random.Generator
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``count`` points uniform by area, and the (outward) unit normal of each one's triangle."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    areas = 0.5 * np.linalg.norm(normals, axis=1)
    normals *= np.sign(np.einsum("ij,ij->i", normals, a + b + c))[:, None] / (2.0 * areas[:, None])
    chosen = rng.choice(len(faces), size=count, p=areas / areas.sum())
    r1, r2 = rng.random(count), rng.random(count)
    root = np.sqrt(r1)
    points = (1 - root)[:, None] * a[chosen] + (root * (1 - r2))[:, None] * b[chosen] + (root * r2)[:, None] * c[chosen]
    return points, normals[chosen]


def facing_faces(
    vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64], t_view_body: npt.NDArray[np.float64]
) -> npt.NDArray[np.int64]:
    """The triangles a per-view prediction covers: those facing the camera, a little past the silhouette."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    normals *= np.sign(np.einsum("ij,ij->i", normals, a + b + c))[:, None]
    centres = (a + b + c) / 3.0 @ t_view_body[:3, :3].T + t_view_body[:3, 3]
    facing = -np.einsum("ij,ij->i", normals @ t_view_body[:3, :3].T, centres)
    seen: npt.NDArray[np.int64] = faces[
        facing > -0.1 * np.linalg.norm(normals, axis=1) * np.linalg.norm(centres, axis=1)
    ]
    return seen


def observe(
    vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64], t_view_body: npt.NDArray[np.float64], index: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """What the depth view records: ~4,000 noisy points of the visible side (body frame) and pixel classes."""
    from scipy import ndimage

    rng = np.random.default_rng(10_000 + index)
    samples, normals = sample_with_faces(vertices, faces, 24_000, rng)
    view = samples @ t_view_body[:3, :3].T + t_view_body[:3, 3]
    facing = -np.einsum("ij,ij->i", normals @ t_view_body[:3, :3].T, view) / np.linalg.norm(view, axis=1)
    front = view[facing > 0.17]  # grazing surfaces return nothing
    u = np.floor(FOCAL * front[:, 0] / front[:, 2] + (WIDTH - 1) / 2 + 0.5).astype(int)
    v = np.floor(FOCAL * front[:, 1] / front[:, 2] + (HEIGHT - 1) / 2 + 0.5).astype(int)
    body = np.zeros((HEIGHT, WIDTH), bool)
    body[v.clip(0, HEIGHT - 1), u.clip(0, WIDTH - 1)] = True
    body = ndimage.binary_fill_holes(ndimage.binary_closing(body, iterations=2))
    classes = body.astype(np.uint8)  # BACKGROUND 0, BODY 1
    rows, columns = np.nonzero(body)
    hand_v, hand_u = rows[len(rows) // 3], columns[len(rows) // 3]  # a hand-like occluder disk over the body
    grid_v, grid_u = np.mgrid[0:HEIGHT, 0:WIDTH]
    hand = (grid_v - hand_v) ** 2 + (grid_u - hand_u) ** 2 <= 14**2
    classes[hand] = 2  # OCCLUDER
    kept = front[~hand[v.clip(0, HEIGHT - 1), u.clip(0, WIDTH - 1)]]
    kept = kept[rng.choice(len(kept), size=min(len(kept), int(rng.integers(3800, 4201))), replace=False)]
    depth = kept[:, 2]
    noise = rng.normal(size=len(kept)) * (0.6 + 1.4e-6 * depth * depth)
    flying = rng.random(len(kept)) < 0.003
    noise[flying] = rng.normal(scale=25.0, size=int(flying.sum()))
    kept = kept * ((depth + noise) / depth)[:, None]  # along the ray, as a depth sensor errs
    body_frame = (kept - t_view_body[:3, 3]) @ t_view_body[:3, :3]
    return body_frame.astype(np.float32), classes


def build(folder: Path, frames: int, points: int) -> None:
    """Write dataset.h5, truth.h5, split.json and submission.h5 into ``folder``."""
    from softprop_data.format import (
        Body,
        BodyPose,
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
    from softprop_data.metrics import sample_surface
    from softprop_data.scoring import SubmissionInfo, SubmissionWriter
    from softprop_data.splits import make_split, write_manifest

    unit, faces = icosphere(4)  # 2,562 vertices, 5,120 triangles
    rest = deformed(unit, 0).astype(np.float32)
    intrinsics = np.array([[FOCAL, 0, (WIDTH - 1) / 2], [0, FOCAL, (HEIGHT - 1) / 2], [0, 0, 1]])
    world_view = np.eye(4)
    world_view[2, 3] = -DISTANCE_MM  # the camera looks along +z at the body
    view = ExternalView(VIEW, intrinsics, (WIDTH, HEIGHT), world_view, 1.0)
    camera = InternalCamera("cam0", np.array([[8.0, 0, 4], [0, 8, 3], [0, 0, 1]]), (8, 6), np.eye(4))
    image = np.zeros((6, 8, 3), np.uint8)  # the format needs an internal camera; scoring never reads it
    sessions = [SessionInfo("s01", "free"), *(SessionInfo(f"s0{i}", "compliant") for i in (2, 3, 4))]
    counts = [TRAIN_FRAMES, *(len(part) for part in np.array_split(np.arange(frames), 3))]
    recorded: list[list[tuple[Frame, npt.NDArray[np.float64]]]] = []
    index = 0
    for count in counts:
        session_frames = []
        for _ in range(count):
            surface = deformed(unit, index)
            t_world_body = pose(index)
            cloud, classes = observe(surface, faces, np.linalg.inv(world_view) @ t_world_body, index)
            frame = Frame(
                time_ns=33_000_000 * index,
                images={"cam0": image},
                clouds={VIEW: ViewCloud(cloud, pixel_class=classes)},
                pose=BodyPose(t_world_body, "tag"),
            )
            session_frames.append((frame, surface))
            index += 1
        recorded.append(session_frames)
    header = {
        "body": Body("bench-ellipsoid", 250.0, rest[::10].copy(), rest_shape=rest, rest_faces=faces),
        "cameras": [camera],
        "views": [view],
        "normalization": Normalization(np.zeros(3), 150.0),
        "source": SourceInfo("simulator", "0" * 64, name="bench_score"),
    }
    for name, with_truth in (("dataset.h5", False), ("truth.h5", True)):
        with DatasetWriter(folder / name, **header) as writer:  # type: ignore[arg-type]
            for info, session_frames in zip(sessions, recorded, strict=True):
                writer.write_session(
                    info,
                    [
                        Frame(f.time_ns, f.images, f.clouds, f.pose, surface.astype(np.float32) if with_truth else None)
                        for f, surface in session_frames
                    ],
                )
    split = folder / "split.json"
    sha = write_manifest(make_split(folder / "dataset.h5", "session", test_sessions=["s02", "s03", "s04"]), split)
    with open_dataset(folder / "dataset.h5") as dataset, open_dataset(folder / "truth.h5") as truth:
        assert dataset.fingerprint == truth.fingerprint, "truth must not enter the content fingerprint"
        fingerprint = dataset.fingerprint
    test = json.loads(split.read_text())["parts"]["test"]["frame_uids"]
    assert len(test) == frames, f"the test part has {len(test)} frames, not {frames}"
    made_for = SubmissionInfo("truth-plus-noise", fingerprint, sha)
    with SubmissionWriter(folder / "submission.h5", made_for, [VIEW]) as submission:
        for position, uid in enumerate(sorted(test)):
            index = TRAIN_FRAMES + position
            surface = deformed(unit, index)
            seen = facing_faces(surface, faces, np.linalg.inv(world_view) @ pose(index))
            rng = np.random.default_rng(20_000 + position)
            predicted = sample_surface(surface, seen, points, 30_000 + position) + rng.normal(size=(points, 3))
            submission.add(uid, {VIEW: predicted})


def workload(frames: int, points: int) -> Path:
    folder = CACHE / f"score-v{LAYOUT}-{frames}f-{points}p"
    if (folder / "submission.h5").exists():
        return folder
    CACHE.mkdir(parents=True, exist_ok=True)
    temporary = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=CACHE))
    started = time.perf_counter()
    try:
        build(temporary, frames, points)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    shutil.rmtree(folder, ignore_errors=True)
    temporary.rename(folder)
    print(f"built the workload in {time.perf_counter() - started:.0f} s: {folder}", flush=True)
    return folder


# -- the runs ---------------------------------------------------------------------------------------------------


def score_command(
    folder: Path, dataset: str, workers: int, profile: Path | None = None
) -> tuple[float, dict[str, Any]]:
    """Wall seconds of `softprop-data score` from start to exit, and its results.json."""
    output = Path(tempfile.mkdtemp(prefix="score-out.", dir=CACHE)) / "out"
    arguments = [str(folder / dataset), "--split", str(folder / "split.json"), "--submission"]
    arguments += [str(folder / "submission.h5"), "-o", str(output), "--workers", str(workers)]
    if profile is None:
        command = [str(Path(sys.executable).parent / "softprop-data"), "score", *arguments]
    else:
        command = [sys.executable, "-m", "cProfile", "-o", str(profile), "-m", "softprop_data.cli", "score", *arguments]
    environment = {key: value for key, value in os.environ.items() if key != "OMP_NUM_THREADS"}
    started = time.perf_counter()
    subprocess.run(command, env=environment, check=True, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - started
    results = json.loads((output / "results.json").read_text())
    shutil.rmtree(output.parent)
    return seconds, results


def recipe(folder: Path, kind: str, workers: int) -> tuple[float, dict[str, Any]]:
    command = [sys.executable, "-c", RECIPE, kind, str(folder / "dataset.h5"), str(folder / "submission.h5")]
    command += [VIEW, str(workers)]
    started = time.perf_counter()
    done = subprocess.run(command, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, check=True)
    return time.perf_counter() - started, json.loads(done.stdout)


def in_memory_pairs(folder: Path) -> list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    import h5py

    with h5py.File(folder / "submission.h5", "r") as submission, h5py.File(folder / "dataset.h5", "r") as data:
        uids = [uid.decode() for uid in submission["frame_uid"][()]]
        points, offsets = submission[f"views/{VIEW}/points"][()], submission[f"views/{VIEW}/offsets"][()]
        gt = {}
        for session in sorted({uid.split("/")[0] for uid in uids}):
            group = data[f"sessions/{session}/clouds/{VIEW}"]
            gt[session] = (group["points"][()], group["offsets"][()])
    pairs = []
    for position, uid in enumerate(uids):
        session, local = uid.split("/")
        cloud, bounds = gt[session]
        truth = cloud[bounds[int(local)] : bounds[int(local) + 1]].astype(np.float64)
        pairs.append((points[offsets[position] : offsets[position + 1]].astype(np.float64), truth))
    return pairs


def parallel_figure(folder: Path, workers: int) -> float:
    from softprop_data.metrics import DEFAULT_TAUS_MM, score_frames_parallel

    pairs = in_memory_pairs(folder)
    list(score_frames_parallel(pairs[:4], DEFAULT_TAUS_MM, workers))  # warm-up: imports, threads, OpenMP
    started = time.perf_counter()
    list(score_frames_parallel(pairs, DEFAULT_TAUS_MM, workers))
    return time.perf_counter() - started


def print_profile(profile: Path) -> None:
    import pstats

    stats = pstats.Stats(str(profile))
    stats.sort_stats("cumulative").print_stats(30)
    stats.sort_stats("tottime").print_stats(20)


def spread(values: list[float]) -> str:
    return ", ".join(f"{value:.2f}" for value in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1230, help="test frames (the split's test part)")
    parser.add_argument("--points", type=int, default=10_000, help="predicted points per frame")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=1, help="timed rounds; the median of each run is reported")
    parser.add_argument("--profile", action="store_true", help="also profile one `score` run with cProfile")
    args = parser.parse_args()
    folder = workload(args.frames, args.points)
    walls: dict[str, list[float]] = {"score": [], "floor": [], "b": [], "a": []}
    floor_seconds, b_compute, a_compute = [], [], []
    for _ in range(args.rounds):
        seconds, b_result = recipe(folder, "pykdtree", args.workers)
        walls["b"].append(seconds)
        b_compute.append(b_result["compute_seconds"])
        seconds, results = score_command(folder, "dataset.h5", args.workers)
        walls["score"].append(seconds)
        assert results["floor"] is None
        assert math.isclose(results["hausdorff_mm"]["mean"], b_result["mean_hausdorff_mm"], rel_tol=1e-12)
        seconds, with_floor = score_command(folder, "truth.h5", args.workers)
        walls["floor"].append(seconds)
        floor_seconds.append(float(with_floor["floor"]["seconds"]))
        assert with_floor["hausdorff_mm"] == results["hausdorff_mm"], "truth must not change the scores"
        seconds, a_result = recipe(folder, "scipy", args.workers)
        walls["a"].append(seconds)
        a_compute.append(a_result["compute_seconds"])
        assert math.isclose(a_result["mean_hausdorff_mm"], b_result["mean_hausdorff_mm"], rel_tol=1e-12)
    parallel = parallel_figure(folder, args.workers)
    median = {name: float(np.median(values)) for name, values in walls.items()}
    score, floor, b, a = median["score"], median["floor"], median["b"], median["a"]
    frames = args.frames
    print(f"{frames} frames x {args.points:,} predicted points, ~4,000 GT points, {args.workers} workers, one view")
    print(f"mean Hausdorff {results['hausdorff_mm']['mean']:.3f} mm (score = both recipes)")
    print(f"wall seconds, process start to exit, {args.rounds} round(s), median [each]:")
    print(f"  score, no truth             {score:7.2f} s  [{spread(walls['score'])}]  (b)/score {b / score:5.2f}x")
    print(f"  score, with truth (floor)   {floor:7.2f} s  [{spread(walls['floor'])}]  (b)/score {b / floor:5.2f}x")
    print(f"    floor: results.json floor.seconds [{spread(floor_seconds)}], wall difference {floor - score:.2f} s")
    print(f"  (b) pykdtree recipe         {b:7.2f} s  [{spread(walls['b'])}]  compute [{spread(b_compute)}]")
    print(f"  (a) cKDTree loop            {a:7.2f} s  [{spread(walls['a'])}]  compute [{spread(a_compute)}]")
    print(f"  (a)/score {a / score:.2f}x without truth, {a / floor:.2f}x with")
    print(f"score_frames_parallel in memory: {parallel:.2f} s ({frames / parallel:.0f} frames/s)")
    options = f"{frames} frames, {args.points:,} points, {args.workers} workers"
    rows = [
        ("score end to end, no truth, against (b)", f"score {score:.2f} s", f"(b) {b:.2f} s", b / score, 1.0),
        ("score end to end, floor on, against (b)", f"score {floor:.2f} s", f"(b) {b:.2f} s", b / floor, 0.5),
        ("score end to end, no truth, against (a)", f"score {score:.2f} s", f"(a) {a:.2f} s", a / score, None),
        (
            "score_frames_parallel in memory, against (b)'s compute",
            f"{frames / parallel:.0f} frames/s",
            f"(b) compute {float(np.median(b_compute)):.2f} s",
            float(np.median(b_compute)) / parallel,
            1.0,
        ),
    ]
    for benchmark, figure, baseline, ratio, goal in rows:
        result = {
            "benchmark": benchmark,
            "figure": f"{figure} ({options})",
            "baseline": baseline,
            "ratio": round(ratio, 2),
            "goal": "record only" if goal is None else f">= {goal:g}",
            "met": None if goal is None else ratio >= goal,
        }
        print("RESULT " + json.dumps(result))
    if args.profile:
        profile = CACHE / "score.prof"
        score_command(folder, "truth.h5", args.workers, profile)
        print_profile(profile)


if __name__ == "__main__":
    main()
