"""How close each board's test frames come to training in shape space (issue #26): the leakage rule's threshold
(the median truth-RMS distance between consecutive frames of one session) and the fraction of test frames whose
nearest training frame is within 1x (the leakage figure), 2x and 4x of it.

    .venv/bin/python scripts/shape-margins.py DATA SPLIT [SPLIT ...]

prints one markdown row per split: board, threshold, and the three fractions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from softprop_data.format.reader import open_dataset
from softprop_data.splits.manifest import read_manifest
from softprop_data.splits.methods import read_frames
from softprop_data.splits.shape import _consecutive, nearest_l2, truth_vectors

MULTIPLES = (1, 2, 4)


def margins(data: Path, split: Path) -> tuple[str, float, list[float], float]:
    manifest = read_manifest(split)
    with open_dataset(data) as dataset:
        frames = read_frames(dataset)
        truth = truth_vectors(dataset)
    if truth is None:
        raise SystemExit(f"{data}: no truth meshes; the shape margins need a dataset with truth")
    vectors, present = truth
    uids = list(frames.uids)
    train = np.isin(uids, manifest.part("train").frame_uids)  # as the leakage report measures it
    test = np.isin(uids, manifest.part("test").frame_uids)
    pairs = _consecutive(frames, present)
    threshold = float(np.median(np.linalg.norm(vectors[pairs + 1] - vectors[pairs], axis=1)))
    nearest = nearest_l2(vectors[test & present], vectors[train & present])
    fractions = [float(np.mean(nearest < k * threshold)) for k in MULTIPLES]
    return manifest.name, threshold, fractions, float(np.median(nearest)) / threshold


def main(argv: list[str]) -> int:
    data, splits = Path(argv[0]), [Path(name) for name in argv[1:]]
    print("| board | shape threshold | within 1x (leakage) | within 2x | within 4x | median nearest |")
    print("|---|---|---|---|---|---|")
    for split in splits:
        name, threshold, fractions, median = margins(data, split)
        cells = " | ".join(f"{100 * fraction:.1f}%" for fraction in fractions)
        print(f"| `{name}` | {threshold:.3g} mm | {cells} | {median:.0f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
