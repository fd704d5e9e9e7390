"""Commands: ``score`` (a submission, every number recomputed) and ``baseline`` (a reference method's submission)."""

from __future__ import annotations

from pathlib import Path

import click

from softprop_data.commands.common import (
    DATA_FILE,
    INPUT_FILE,
    OUTPUT_FILE,
    OUTPUT_FOLDER,
    capped,
    json_option,
    overwrite_option,
    part_option,
    print_json,
    progress,
    split_option,
    workers_option,
)
from softprop_data.commands.scheduling import scheduler_option

__all__ = ["COMMANDS"]

_BASELINES = ["knn", "linear", "rest"]  # softprop_data.baselines.BASELINES, known without importing the library
_TABLE = [
    "hausdorff_mm",
    "hd95_mm",
    "chamfer_mm",
    "fscore@5mm",
    "fscore@10mm",
    "visible_hausdorff_mm",
    "visible_hd95_mm",
    "legacy_deepsoro_m2",
]


@click.command("score")
@click.argument("dataset", type=INPUT_FILE)
@split_option(help="The split manifest the submission was made for.")
@click.option("--submission", type=DATA_FILE, required=True, help="The predictions (softprop-submission HDF5).")
@click.option(
    "-o",
    "--output",
    type=OUTPUT_FOLDER,
    required=True,
    help="Folder for results.json, per_frame.csv and plots (new or empty).",
)
@part_option("The split part to score.")
@workers_option("Threads (local) or worker processes (--scheduler dask) scoring whole frames.")
@scheduler_option("With Dask, chunks of frames are scored in tasks; the results equal a local run's.")
@click.option(
    "--labels",
    type=INPUT_FILE,
    help="The labels.h5 of a public DATASET (from export-public): the hidden clouds to score against.",
)
@json_option("Print results.json instead of a table.")
def score(
    dataset: Path,
    split_path: Path,
    submission: Path,
    output: Path,
    part: str,
    workers: int,
    as_json: bool,
    labels: Path | None = None,
    scheduler: str = "local",
) -> None:
    """Score SUBMISSION on a part of DATASET's split: Hausdorff, Chamfer, F-score, plain and occlusion-aware."""
    from softprop_data.scoring.score import score_submission

    result = score_submission(
        dataset,
        split_path,
        submission,
        output,
        part=part,
        workers=workers,
        progress=progress("score", None),
        labels=labels,
        scheduler=scheduler,
    )
    if as_json:
        print_json(result.results)
        return
    scores = result.scores
    click.echo(f"{scores.method}: {scores.frames} frames of part {part}, {scores.metric_version}")
    floor = scores.floor.metrics if scores.floor is not None else {}
    click.echo(f"  {'metric':<30}{'mean':>10}{'median':>10}{'max':>10}{'p95':>10}{'floor mean':>12}")
    for name in _TABLE:
        if name in scores.metrics:
            stats = scores.metrics[name].overall
            label = name + (" (legacy, m²)" if name == "legacy_deepsoro_m2" else "")
            reference = f"{floor[name].overall['mean']:>12.3f}" if name in floor else f"{'-':>12}"
            click.echo(
                f"  {label:<30}{stats['mean']:>10.3f}{stats['median']:>10.3f}{stats['max']:>10.3f}"
                f"{stats['p95']:>10.3f}{reference}"
            )
    click.echo(f"  relative error {scores.relative_error:.4f} (mean Hausdorff / body size)")
    click.echo(f"  floor: {scores.floor_note}")
    click.echo(f"{result.output}: results.json, per_frame.csv, plots")


@click.command("baseline")
@click.argument("name", type=click.Choice(_BASELINES))
@click.argument("dataset", type=INPUT_FILE)
@split_option(help="The split: the baseline fits on its train part (linear chooses on its val part).")
@click.option("-o", "--output", type=OUTPUT_FILE, required=True, help="The submission to write.")
@part_option("The split part to predict.")
@click.option(
    "--dims",
    type=capped("dims"),
    default=512,
    show_default=True,
    help="knn: PCA components (capped by the training size).",
)
@overwrite_option()
@json_option("Print what was written as JSON.")
def baseline(
    name: str, dataset: Path, split_path: Path, output: Path, part: str, dims: int, overwrite: bool, as_json: bool
) -> None:
    """Fit a reference baseline and write its submission: the paper's knn, linear (ridge from the images to the
    truth's shape PCA, chosen on val) or the rest shape."""
    from softprop_data.baselines import run_baseline

    summary = run_baseline(
        name, dataset, split_path, output, part=part, dims=dims, overwrite=overwrite, progress=progress(name, None)
    )
    if as_json:
        print_json(summary.to_dict())
        return
    click.echo(
        f"{output}: {name} predictions for {summary.frames} frames, {summary.runtime_ms_per_frame:.2f} ms/frame, "
        f"{summary.stored_floats:,} stored floats"
    )
    if summary.choice is not None:
        click.echo(f"  {summary.choice.describe()}")


COMMANDS: list[click.Command] = [score, baseline]
