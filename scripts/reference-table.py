"""The reference entries' table (issue #19): per preset and method, the mean symmetric Hausdorff over the test frames
under the plain and the visible protocol, each with a bootstrap 95% interval over frames, and each method's change
against knn, beside the floor (the oracle at 10,000 points); then, for the v3 boards, issue #27's goals for each network
(visible protocol, the boards' ranking metric): on an interp board its excess over the floor at most half the better
baseline's, (m - floor) <= 0.5 (min(knn, rest) - floor); on a compose board below both rest and knn, with a 95%
interval that overlaps neither of theirs.

    .venv/bin/python scripts/reference-table.py WORK PRESET:METHOD ...

reads WORK/<preset>.<method>.scores/per_frame.csv (from `softprop-data score`) and WORK/<preset>.h5 with the published
split leaderboard/presets/<preset>.split.json; prints markdown. A v3 board's name is <preset>-<board> (toy-v3-interp):
its data is WORK/<preset>.h5.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

RESAMPLES = 2000


def bootstrap(values: np.ndarray) -> tuple[float, float]:
    """The 2.5th and 97.5th percentiles of the mean over frames resampled with replacement (seed 0)."""
    rng = np.random.default_rng(0)
    means = values[rng.integers(0, len(values), (RESAMPLES, len(values)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def frames(work: Path, preset: str, method: str) -> pd.DataFrame:
    scores = pd.read_csv(work / f"{preset}.{method}.scores" / "per_frame.csv")
    return scores.groupby("frame_uid").mean(numeric_only=True)


def dataset_name(board: str) -> str:
    """The preset whose file a board scores: toy-v3 for toy-v3-interp and toy-v3-compose, the name itself before v3."""
    body, _, kind = board.rpartition("-")
    return body if kind in ("interp", "compose") else board


def floor_row(work: Path, preset: str) -> dict[str, float]:
    cached = work / f"{preset}.floor.json"
    if not cached.exists():
        from softprop_data.scoring.floor import score_floor

        split = Path("leaderboard/presets") / f"{preset}.split.json"
        metrics = score_floor(work / f"{dataset_name(preset)}.h5", split, points=10_000).to_dict()["metrics"]
        cached.write_text(json.dumps({key: metrics[key] for key in ("hausdorff_mm", "visible_hausdorff_mm")}))
    stored = json.loads(cached.read_text())
    return {key: float(stored[key]["mean"]) for key in ("hausdorff_mm", "visible_hausdorff_mm")}


def interval(values: np.ndarray) -> tuple[float, float, float]:
    low, high = bootstrap(values)
    return float(values.mean()), low, high


def cell(values: np.ndarray) -> str:
    mean, low, high = interval(values)
    return f"{mean:.1f} ({low:.1f}-{high:.1f})"


def change(value: float, knn: float) -> str:
    return "" if knn == 0 else f"{100 * (value - knn) / knn:+.0f}%"


BASELINES = ("knn", "rest", "linear")


def interp_goal(method: str, mean: float, floor: float, knn: float, rest: float) -> str:
    better = min(knn, rest)
    allowed = 0.5 * (better - floor)
    verdict = "met" if mean - floor <= allowed else "not met"
    return (
        f"- {method}: excess {mean - floor:.1f} mm over the floor {floor:.1f}; allowed {allowed:.1f} "
        f"(half of {better - floor:.1f}, {'knn' if knn < rest else 'rest'}'s): **{verdict}** "
        f"({100 * (mean - floor) / (better - floor):.0f}% of the better baseline's excess)"
    )


def compose_goal(method: str, ours: tuple[float, float, float], others: dict[str, tuple[float, float, float]]) -> str:
    parts, met = [], True
    for name, (mean, low, high) in others.items():
        below, apart = ours[0] < mean, ours[2] < low
        met = met and below and apart
        parts.append(
            f"{name} {mean:.1f} ({low:.1f}-{high:.1f}): {'below' if below else 'not below'}"
            f"{', intervals apart' if apart else ', intervals overlap' if below else ''}"
        )
    return (
        f"- {method} {ours[0]:.1f} ({ours[1]:.1f}-{ours[2]:.1f}) against "
        + "; ".join(parts)
        + (f": **{'met' if met else 'not met'}**")
    )


def goals(work: Path, entries: list[list[str]]) -> None:
    """Issue #27's goals, item 6, per v3 board and network, by the visible protocol."""
    boards = [
        preset for preset in dict.fromkeys(preset for preset, _ in entries) if preset.endswith(("-interp", "-compose"))
    ]
    for preset in boards:
        methods = [method for name, method in entries if name == preset and method not in BASELINES]
        if not methods:
            continue
        visible = {
            name: frames(work, preset, name)["visible_hausdorff_mm"].to_numpy() for name in ("knn", "rest", *methods)
        }
        print(f"\n`{preset}` (visible mean Hausdorff, mm):")
        for method in methods:
            if preset.endswith("-interp"):
                floor = floor_row(work, preset)["visible_hausdorff_mm"]
                print(interp_goal(method, visible[method].mean(), floor, visible["knn"].mean(), visible["rest"].mean()))
            else:
                others = {name: interval(visible[name]) for name in ("rest", "knn")}
                print(compose_goal(method, interval(visible[method]), others))


def main(argv: list[str]) -> int:
    work, entries = Path(argv[0]), [entry.split(":", 1) for entry in argv[1:]]
    print(
        "| preset | method | mean Hausdorff mm (95% CI) | against knn | visible mean Hausdorff mm (95% CI) "
        "| against knn | median | Chamfer mean |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for preset in dict.fromkeys(preset for preset, _ in entries):
        knn = frames(work, preset, "knn")
        for method in [method for name, method in entries if name == preset]:
            table = frames(work, preset, method)
            plain, visible = table["hausdorff_mm"].to_numpy(), table["visible_hausdorff_mm"].to_numpy()
            print(
                f"| `{preset}` | {method} | {cell(plain)} | {change(plain.mean(), knn['hausdorff_mm'].mean())} | "
                f"{cell(visible)} | {change(visible.mean(), knn['visible_hausdorff_mm'].mean())} | "
                f"{np.median(plain):.1f} | {table['chamfer_mm'].mean():.2f} |"
            )
        floor = floor_row(work, preset)
        plain_floor, visible_floor = floor["hausdorff_mm"], floor["visible_hausdorff_mm"]
        print(f"| `{preset}` | floor (oracle, 10,000 points) | {plain_floor:.1f} | | {visible_floor:.1f} | | | |")
    goals(work, entries)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
