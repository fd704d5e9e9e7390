"""Ablations like the paper's Tables III and IV: accuracy against image resolution and latent size.

Each setting trains a fresh run (the others at their defaults) for the same steps (or epochs, or
time budget),
predicts the scored part and scores it with ``softprop_data.scoring`` (mean, median and max
symmetric Hausdorff in mm). Image resolution varies with the latent size at its default, and
the latent size with the resolution at its default, as in the paper. A rerun into the same
folder resumes each setting's run.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TypedDict, cast

from softprop_data._atomic import atomic_destination
from softprop_data.models.checkpoint import RUN_FILE, ParameterCounts, RunDescription, read_run
from softprop_data.models.errors import ModelError
from softprop_data.models.predict import predict
from softprop_data.models.train import TrainConfig, train

__all__ = ["AblationRow", "AblationScores", "ablate", "ablation_settings"]


class AblationScores(TypedDict):
    """One setting's scores on the scored part, kept in its run folder for reruns."""

    hausdorff_mean_mm: float
    hausdorff_median_mm: float
    hausdorff_max_mm: float
    chamfer_mean_mm: float
    runtime_ms_per_frame: float


class AblationRow(AblationScores):
    """One row of Table III (``image_res``) or IV (``latent``)."""

    table: str
    setting: str
    epochs: int  # history rows (one per validation)
    steps: int  # optimizer steps trained
    parameters: ParameterCounts


def ablation_settings(
    base: TrainConfig, resolutions: Sequence[int], latents: Sequence[int]
) -> list[tuple[str, str, TrainConfig]]:
    """(table, label, config) per setting: ``image_res`` rows, then ``latent`` rows."""
    if not resolutions and not latents:
        raise ModelError("give at least one --image-res or --latent value to ablate")
    settings = [("image_res", f"{side}x{side}", replace(base, image_size=(side, side))) for side in resolutions]
    settings += [("latent", str(size), replace(base, latent=size, project=True)) for size in latents]
    return settings


def _score(run_dir: Path, dataset: Path, split: Path, part: str, points: int, workers: int) -> AblationScores:
    """Predict and score ``part`` with the run; the row is kept in the run folder for reruns."""
    import shutil

    from softprop_data.scoring.score import score_submission

    submission, scores = run_dir / f"pred-{part}.h5", run_dir / f"score-{part}"
    shutil.rmtree(scores, ignore_errors=True)  # from a run that has trained since
    prediction = predict(run_dir, dataset, split, submission, part=part, points=points, overwrite=True)
    result = score_submission(dataset, split, submission, scores, part=part, workers=workers)
    hausdorff = result.results["hausdorff_mm"]
    row = AblationScores(
        hausdorff_mean_mm=hausdorff["mean"],
        hausdorff_median_mm=hausdorff["median"],
        hausdorff_max_mm=hausdorff["max"],
        chamfer_mean_mm=result.results["chamfer_mm"]["mean"],
        runtime_ms_per_frame=prediction.runtime_ms_per_frame,
    )
    with atomic_destination(run_dir / f"ablate-{part}.json") as temporary:
        temporary.write_text(json.dumps(row, indent=2))
    return row


def _trained_and_scored(
    run_dir: Path, dataset: Path, split: Path, config: TrainConfig, part: str, points: int, workers: int
) -> tuple[RunDescription, AblationScores]:
    """Train (or resume) one setting; score it unless an earlier run already scored these weights."""
    resume = (run_dir / RUN_FILE).exists()
    epochs_before = len(read_run(run_dir)["history"]) if resume else 0
    run = train(dataset, split, run_dir, config, resume=resume)
    kept = run_dir / f"ablate-{part}.json"
    if len(run["history"]) == epochs_before and kept.exists():
        return run, cast(AblationScores, json.loads(kept.read_text()))
    return run, _score(run_dir, dataset, split, part, points, workers)


def ablate(
    dataset_path: str | os.PathLike[str],
    split_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    base: TrainConfig,
    *,
    resolutions: Sequence[int] = (),
    latents: Sequence[int] = (),
    part: str = "test",
    points: int = 10_000,
    workers: int = 2,
    progress: Callable[[str], None] | None = None,
) -> list[AblationRow]:
    """Train, predict and score each setting into ``output/<table>-<label>/``; write ``output/ablate.json``."""
    folder = Path(output)
    rows: list[AblationRow] = []
    for table, label, config in ablation_settings(base, resolutions, latents):
        run_dir = folder / f"{table}-{label}"
        if progress is not None:
            progress(f"{table} {label}")
        run, scores = _trained_and_scored(run_dir, Path(dataset_path), Path(split_path), config, part, points, workers)
        epochs = len(run["history"])
        steps = int(run.get("step", 0))
        rows.append(
            AblationRow(table=table, setting=label, epochs=epochs, steps=steps, parameters=run["parameters"], **scores)
        )
    with atomic_destination(folder / "ablate.json") as temporary:
        temporary.write_text(json.dumps({"base": base.to_dict(), "part": part, "rows": rows}, indent=2))
    return rows
