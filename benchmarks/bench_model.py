"""The reference model's targets: decoder speed-up, inference Hz, and accuracy against KNN.

Speed (always): an untrained DeepSoRo network in the toy's configuration (5 cameras, 64x64,
latent 512, one view) at batch 1. At 10,000 points it times the decoder with the cached term
W1 l(g) + b1 against the plain formula f(l(g) + c), in the same process (goal: >= 1.8x), and
reports whole-network Hz at 10,000 and 40,000 points (the paper: 430 Hz on a TITAN Xp, 2%
slower at 40,000; on this CPU the Hz are only for the record).

Accuracy (``--accuracy``): for each body (toy: free deformation, balloon: compliant with
hands), simulate ``--frames`` frames over 4 sessions, split by session, run ``knn`` and
``rest``, train ``deepsoro`` for ``--budget`` minutes on the CPU, predict, score; print the
mean Hausdorff of each and deepsoro's reduction against KNN (the paper: 77% free, 51%
compliant; the goal here: >= 50% and below rest).

    .venv/bin/python benchmarks/bench_model.py [--accuracy] [--frames 2000] [--budget 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

QUICK_ARGS = ("--points-check", "2000")


def speed(points: int) -> list[dict[str, Any]]:
    import torch

    from softprop_data.models.bench import bench_network, time_call
    from softprop_data.models.network import ModelConfig, ShapeNetwork
    from softprop_data.models.prototypes import make_prototype

    torch.manual_seed(0)
    network = ShapeNetwork(ModelConfig("deepsoro", ("kinect0",), channels=15, image_size=(64, 64))).eval()
    decoder = network.decoder("kinect0")
    prototype = torch.from_numpy(make_prototype("grid", points))
    codes = torch.randn(1, 512)
    with torch.no_grad():
        plain = time_call(lambda: decoder.forward_plain(codes, prototype), torch.device("cpu"), min_seconds=2.0)
        decoder.cache(prototype)
        cached = time_call(lambda: decoder(codes, prototype), torch.device("cpu"), min_seconds=2.0)
        difference = float((decoder(codes, prototype) - decoder.forward_plain(codes, prototype)).abs().max())
    print(
        f"decoder at {points} points, batch 1: plain {1000 * plain:.1f} ms, cached {1000 * cached:.1f} ms "
        f"({plain / cached:.2f}x), max |difference| {difference:.2e} (normalised units)"
    )
    rows = bench_network(network, [points, 4 * points], torch.device("cpu"), min_seconds=2.0, plain=False)
    for row in rows:
        print(f"network at {row.points} points, batch 1: {row.hz:.1f} Hz ({row.ms_per_frame:.1f} ms/frame)")
    slowdown = rows[0].hz / rows[1].hz
    return [
        {
            "benchmark": f"DeepSoRo decoder at {points} points, batch 1, CPU",
            "figure": f"cached {1000 * cached:.1f} ms/frame",
            "baseline": f"plain f(l(g) + c): {1000 * plain:.1f} ms",
            "ratio": round(plain / cached, 2),
            "goal": ">= 1.8",
            "met": plain / cached >= 1.8,
        },
        {
            "benchmark": f"DeepSoRo network Hz, batch 1, CPU, {points} vs {4 * points} points",
            "figure": f"{rows[0].hz:.1f} Hz at {points}, {rows[1].hz:.1f} Hz at {4 * points}",
            "baseline": f"{points} points",
            "ratio": round(slowdown, 2),
            "goal": "record only on CPU (GPU goal: >= 430 Hz, < 1.05x slower)",
            "met": True,
        },
    ]


def _mean_hausdorff(dataset: Path, split: Path, submission: Path, folder: Path) -> dict[str, float]:
    from softprop_data.scoring.score import score_submission

    results = score_submission(dataset, split, submission, folder).results
    return {"hausdorff_mean_mm": results["hausdorff_mm"]["mean"], "chamfer_mean_mm": results["chamfer_mm"]["mean"]}


def accuracy(body: str, frames: int, budget: float, image_res: int, root: Path) -> dict[str, Any]:
    from softprop_data.baselines import run_baseline
    from softprop_data.models import TrainConfig, predict, train
    from softprop_data.simulate import SimulationConfig, simulate
    from softprop_data.splits import make_split, write_manifest

    folder = root / body
    folder.mkdir(parents=True, exist_ok=True)
    dataset = folder / f"{body}.h5"
    if not dataset.exists():
        config = SimulationConfig(body, frames=frames, sessions=4, seed=7, views=1, depth_size=(160, 120))  # type: ignore[arg-type]
        simulate(config, dataset)
    split = folder / "split.json"
    write_manifest(make_split(dataset, "session", leakage=False), split)
    scores: dict[str, Any] = {}
    for name in ("knn", "rest"):
        run_baseline(name, dataset, split, folder / f"{name}.h5", overwrite=True)
        scores[name] = _mean_hausdorff(dataset, split, folder / f"{name}.h5", folder / f"{name}-scores")
    started = time.monotonic()
    config = TrainConfig(epochs=1000, image_size=(image_res, image_res), points=1024, budget_minutes=budget)
    run = train(dataset, split, folder / "run", config, resume=(folder / "run" / "run.json").exists())
    minutes = (time.monotonic() - started) / 60
    predict(folder / "run", dataset, split, folder / "deepsoro.h5", points=10_000, overwrite=True)
    scores["deepsoro"] = _mean_hausdorff(dataset, split, folder / "deepsoro.h5", folder / "deepsoro-scores")
    reduction = 1.0 - scores["deepsoro"]["hausdorff_mean_mm"] / scores["knn"]["hausdorff_mean_mm"]
    print(f"{body}: {frames} frames, {len(run['history'])} epochs in {minutes:.1f} min")
    for name, value in scores.items():
        print(
            f"  {name:<9} mean Hausdorff {value['hausdorff_mean_mm']:7.2f} mm, "
            f"Chamfer {value['chamfer_mean_mm']:6.2f} mm"
        )
    print(f"  deepsoro against knn: {100 * reduction:.0f}% lower mean Hausdorff")
    return {
        "benchmark": f"deepsoro vs knn mean Hausdorff, simulated {body}, session split, {budget:g} min CPU",
        "figure": f"deepsoro {scores['deepsoro']['hausdorff_mean_mm']:.2f} mm "
        f"(rest {scores['rest']['hausdorff_mean_mm']:.2f} mm)",
        "baseline": f"knn {scores['knn']['hausdorff_mean_mm']:.2f} mm",
        "ratio": round(reduction, 3),
        "goal": ">= 0.5 reduction and below rest",
        "met": reduction >= 0.5 and scores["deepsoro"]["hausdorff_mean_mm"] < scores["rest"]["hausdorff_mean_mm"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points-check", type=int, default=10_000, help="Points for the speed check.")
    parser.add_argument("--accuracy", action="store_true", help="Also run the (long) accuracy comparison.")
    parser.add_argument("--bodies", default="toy,balloon")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--budget", type=float, default=30.0, help="Training minutes per body.")
    parser.add_argument("--image-res", type=int, default=32)
    parser.add_argument("--root", type=Path, default=Path("/tmp/softprop-bench-model"))
    options = parser.parse_args()
    results = speed(options.points_check)
    if options.accuracy:
        for body in options.bodies.split(","):
            results.append(accuracy(body, options.frames, options.budget, options.image_res, options.root))
    for result in results:
        print("RESULT " + json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
