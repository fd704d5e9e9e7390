"""The reference models' diagnosis (issue #27, item 1): the error on training frames and on val, and a data-size curve.

Every figure is scored on the board's **val** part or on training frames, never on a test part: the choices made from
it (which network, which options) must not see the test sessions.

- ``rest``: scored on a sample of the training frames and on val (it fits nothing: the two should agree, up to how
  the sessions differ).
- ``linear``: on val (where it chose its features, components and ridge: optimistic), and on a sample of training
  frames left out of its fit (parts cannot overlap), which tells within-session error, not the in-sample fit.
- ``knn``: on training frames by leave-one-session-out (each training session predicted by a KNN fitted on the
  others: in-sample, every frame would copy itself and score the floor), and on val.
- ``deepsoro`` (or any ``--network`` option set): a data-size curve, trained on the first 1, 2, 4 and 6 training
  sessions at the same step count, each scored on a sample of its own training frames (through the library:
  ``predict(..., allow_trained_frames=True)``, which the command never offers) and on val. Train far below val is
  over-fitting; both high and level is under-fitting; val falling with every doubling is a lack of data.

Scores are ``visible_hausdorff_mm.mean`` (the ranking metric), the plain ``hausdorff_mm.mean`` and ``chamfer_mm.mean``.
Each finished row is added to ``--output`` (JSON) at once, and a rerun skips the rows it holds, so the work spreads
over sessions (a run folder under ``--work`` that is cut off resumes exactly: ``train --resume``). Training runs on one
torch thread (the bits depend on the count: docs/models.md).

    .venv/bin/python benchmarks/diagnose.py DATA.h5 --split leaderboard/presets/toy-v3-interp.split.json \\
        --output benchmarks/diagnosis/toy-v3.json [--work build/diagnosis/toy-v3] [--steps 1500] [--sessions 1,2,4,6]
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from softprop_data._atomic import atomic_destination
from softprop_data.baselines import run_baseline
from softprop_data.scoring.score import score_submission
from softprop_data.splits import SplitManifest, SplitPart, read_manifest, write_manifest

METRICS = ("visible_hausdorff_mm", "hausdorff_mm", "chamfer_mm")
TRAIN_OPTIONS: dict[str, Any] = {
    "image_size": (32, 32),
    "points": 1024,
    "batch_size": 16,
    "learning_rate": 1e-4,
    "seed": 0,
    "device": "cpu",
}
NETWORKS: dict[str, dict[str, Any]] = {
    "deepsoro": {"model": "deepsoro", "prototype": "grid"},  # the paper's: a decoder per view, cloud supervision
    "deepsoro-body": {"model": "deepsoro", "prototype": "body", "target": "body"},
    "deepsoro-body-truth": {"model": "deepsoro", "prototype": "body", "target": "body", "supervision": "truth"},
    "residual-clouds": {"model": "residual", "target": "body"},
    "residual-truth": {"model": "residual", "target": "body", "supervision": "truth"},
    "residual-truth-lr1e-3": {"model": "residual", "target": "body", "supervision": "truth", "learning_rate": 1e-3},
}
Row = dict[str, Any]


def _every(uids: Sequence[str], count: int) -> tuple[str, ...]:
    """``count`` uids evenly spaced over ``uids`` (all of them when there are fewer)."""
    if len(uids) <= count:
        return tuple(uids)
    return tuple(uids[round(i * (len(uids) - 1) / (count - 1))] for i in range(count)) if count > 1 else (uids[0],)


def derived_manifest(board: SplitManifest, name: str, train: Sequence[str], test: Sequence[str]) -> SplitManifest:
    """The board's frames with another train and test part (val kept), everything else dropped."""
    val = board.part("val")
    taken = set(train) | set(test) | set(val.frame_uids)
    everything = [uid for part in board.parts for uid in part.frame_uids]
    parts = {"train": tuple(train), "val": val.frame_uids, "test": tuple(test)}
    parts["dropped"] = tuple(uid for uid in everything if uid not in taken)
    return dataclasses.replace(
        board,
        name=name,
        parts=tuple(SplitPart(part, uids, _sessions(uids)) for part, uids in parts.items()),
        leakage=None,
        training_identity=None,
        counts={},
    )


def _sessions(uids: Sequence[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(uid.split("/", 1)[0] for uid in uids))


def _summary(results: dict[str, Any]) -> dict[str, float]:
    """The metrics' means, and the floor's visible Hausdorff on the same frames (at the submission's points)."""
    summary = {f"{metric}.mean": float(results[metric]["mean"]) for metric in METRICS}
    floor = (results.get("floor") or {}).get("metrics", {}).get("visible_hausdorff_mm")
    if floor is not None:
        summary["floor_visible_hausdorff_mm.mean"] = float(floor["mean"])
    return summary


def table(rows: Sequence[Row]) -> str:
    """The rows as a markdown table: method, training sessions, steps, part, frames, the metrics, the floor."""
    lines = [
        "| method | training sessions | steps | scored on | frames | visible Hausdorff (mm) | Hausdorff (mm) "
        "| Chamfer (mm) | floor (mm) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        floor = row.get("floor_visible_hausdorff_mm.mean")
        cells = [row["method"], row["sessions"], row.get("steps", "-"), row["part"], row["frames"]]
        cells += [f"{row[f'{metric}.mean']:.1f}" for metric in METRICS]
        cells.append("-" if floor is None else f"{floor:.1f}")
        lines.append("| " + " | ".join(str(cell) for cell in cells) + " |")
    return "\n".join(lines)


class Diagnosis:
    """The rows of ``--output``, each scored once and kept; a rerun skips what is there."""

    def __init__(self, dataset: Path, board_path: Path, work: Path, output: Path) -> None:
        self.dataset, self.board_path, self.work, self.output = dataset, board_path, work, output
        self.board = read_manifest(board_path)
        self.rows: list[Row] = json.loads(output.read_text())["rows"] if output.exists() else []
        work.mkdir(parents=True, exist_ok=True)

    def has(self, key: Row) -> bool:
        return any(all(row.get(name) == value for name, value in key.items()) for row in self.rows)

    def add(self, row: Row) -> None:
        """Appends ``row`` to the rows on disk, re-read under a lock: two diagnoses may share one ``--output``."""
        self.output.parent.mkdir(parents=True, exist_ok=True)
        with open(self.output.with_name(self.output.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            self.rows = json.loads(self.output.read_text())["rows"] if self.output.exists() else []
            self.rows.append(row)
            document = {"dataset": self.board.dataset_name, "board": self.board.name, "rows": self.rows}
            with atomic_destination(self.output) as temporary:
                temporary.write_text(json.dumps(document, indent=1) + "\n")
        print(json.dumps(row), flush=True)

    def manifest(self, name: str, train: Sequence[str], test: Sequence[str]) -> Path:
        path = self.work / f"{name}.split.json"
        write_manifest(derived_manifest(self.board, name, train, test), path)
        return path

    def score(self, split: Path, submission: Path, part: str) -> dict[str, float]:
        scores = self.work / f"{submission.stem}.{part}.scores"
        if not (scores / "results.json").exists():
            score_submission(self.dataset, split, submission, scores, part=part)
        return _summary(json.loads((scores / "results.json").read_text()))


def train_sample(diagnosis: Diagnosis, sessions: Sequence[str], count: int) -> tuple[str, ...]:
    """``count`` training frames spread evenly over ``sessions`` (the same share from each)."""
    uids = diagnosis.board.part("train").frame_uids
    per_session = max(1, count // len(sessions))
    return tuple(
        uid for session in sessions for uid in _every([u for u in uids if u.startswith(session + "/")], per_session)
    )


def baseline_rows(diagnosis: Diagnosis, sample: int) -> None:
    train = diagnosis.board.part("train")
    for method in ("rest", "knn"):
        key = {"method": method, "part": "val", "sessions": len(train.sessions)}
        if not diagnosis.has(key):
            split = diagnosis.manifest(f"{method}-val", train.frame_uids, ())
            diagnosis.add({**key, **_baseline(diagnosis, method, split, "val")})
    key = {"method": "rest", "part": "train", "sessions": len(train.sessions)}
    if not diagnosis.has(key):
        split = diagnosis.manifest("rest-train", (), train_sample(diagnosis, train.sessions, sample))
        diagnosis.add({**key, **_baseline(diagnosis, "rest", split, "test")})
    key = {"method": "linear", "part": "val", "sessions": len(train.sessions)}
    if not diagnosis.has(key):
        split = diagnosis.manifest("linear-val", train.frame_uids, ())
        diagnosis.add({**key, **_baseline(diagnosis, "linear", split, "val")})
    key = {"method": "linear", "part": "train frames held out of the fit", "sessions": len(train.sessions)}
    if not diagnosis.has(key):  # parts cannot overlap: the scored training frames are left out of its fit
        sampled = train_sample(diagnosis, train.sessions, sample)
        others = [uid for uid in train.frame_uids if uid not in set(sampled)]
        split = diagnosis.manifest("linear-train", others, sampled)
        diagnosis.add({**key, **_baseline(diagnosis, "linear", split, "test")})
    for held in train.sessions:  # knn's training error: each session predicted from the others
        key = {"method": "knn", "part": f"leave-out {held}", "sessions": len(train.sessions) - 1}
        if diagnosis.has(key):
            continue
        others = [uid for uid in train.frame_uids if not uid.startswith(held + "/")]
        split = diagnosis.manifest(f"knn-loso-{held}", others, train_sample(diagnosis, [held], sample // 6))
        diagnosis.add({**key, **_baseline(diagnosis, "knn", split, "test")})


def _baseline(diagnosis: Diagnosis, method: str, split: Path, part: str) -> Row:
    submission = diagnosis.work / f"{split.name.removesuffix('.split.json')}.{method}.h5"
    started = time.perf_counter()
    if not submission.exists():
        run_baseline(method, diagnosis.dataset, split, submission, part=part)
    frames = len(read_manifest(split).part(part).frame_uids)
    return {"frames": frames, **diagnosis.score(split, submission, part), "seconds": time.perf_counter() - started}


def curve_rows(diagnosis: Diagnosis, network: str, steps: int, counts: Sequence[int], sample: int) -> None:
    import torch

    from softprop_data.models import TrainConfig, predict, train

    torch.set_num_threads(1)
    train_part = diagnosis.board.part("train")
    for count in counts:
        sessions = train_part.sessions[:count]
        name = f"{network}-{count}s-{steps}"
        keys = [{"method": network, "part": part, "sessions": count, "steps": steps} for part in ("train", "val")]
        if all(diagnosis.has(key) for key in keys):
            continue
        uids = [uid for uid in train_part.frame_uids if uid.split("/", 1)[0] in sessions]
        split = diagnosis.manifest(name, uids, ())
        sampled = train_sample(diagnosis, sessions, sample)  # scored as the test part of a manifest of their own
        evaluation = diagnosis.manifest(f"{name}-train", [uid for uid in uids if uid not in set(sampled)], sampled)
        run_dir = diagnosis.work / name
        config = TrainConfig(**{**TRAIN_OPTIONS, **NETWORKS[network]}, steps=steps, eval_every=max(1, steps // 10))
        started = time.perf_counter()
        run = train(diagnosis.dataset, split, run_dir, config, resume=(run_dir / "run.json").exists())
        seconds = time.perf_counter() - started
        for key, part in zip(keys, ("train", "val"), strict=True):
            if diagnosis.has(key):
                continue
            submission = diagnosis.work / f"{name}.{part}.h5"
            manifest, scored = (evaluation, "test") if part == "train" else (split, "val")
            if not submission.exists():
                predict(run_dir, diagnosis.dataset, manifest, submission, part=scored, allow_trained_frames=True)
            frames = len(read_manifest(manifest).part(scored).frame_uids)
            scores = diagnosis.score(manifest, submission, scored)
            best: dict[str, Any] = dict(run["best"] or {})
            diagnosis.add(
                {
                    **key,
                    "frames": frames,
                    **scores,
                    "train_seconds": seconds,
                    "best_step": best.get("step"),
                    "best_val_loss": best.get("val_loss"),
                }
            )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--split", type=Path, required=True, help="the board's manifest (its train and val parts)")
    parser.add_argument("--output", type=Path, required=True, help="JSON rows, kept and extended")
    parser.add_argument("--work", type=Path, default=Path("build/diagnosis"))
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--sessions", default="1,2,4,6", help="training sessions of each curve point")
    parser.add_argument("--network", default="deepsoro", choices=sorted(NETWORKS))
    parser.add_argument("--sample", type=int, default=300, help="training frames scored per row")
    parser.add_argument("--what", default="baselines,curve", help="baselines, curve, or both")
    parser.add_argument("--table", action="store_true", help="print the rows of --output as markdown; run nothing")
    args = parser.parse_args(argv)
    if args.table:
        print(table(json.loads(args.output.read_text())["rows"]))
        return 0
    diagnosis = Diagnosis(args.dataset, args.split, args.work, args.output)
    jobs: dict[str, Callable[[], None]] = {
        "baselines": lambda: baseline_rows(diagnosis, args.sample),
        "curve": lambda: curve_rows(
            diagnosis, args.network, args.steps, [int(count) for count in args.sessions.split(",")], args.sample
        ),
    }
    for job in args.what.split(","):
        jobs[job]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
