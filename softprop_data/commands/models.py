"""Commands: train, predict, bench and ablate the reference models (torch, the ``[models]`` extra)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click
from click.core import ParameterSource

from softprop_data.commands.common import (
    INPUT_FILE,
    OUTPUT_FILE,
    OUTPUT_FOLDER,
    capped,
    capped_list,
    count_option,
    json_option,
    output_option,
    overwrite_option,
    part_option,
    print_json,
    progress,
    split_option,
)
from softprop_data.commands.model_options import (
    model_device_option,
    model_option,
    train_config,
    training_options,
)

if TYPE_CHECKING:
    from softprop_data.models.train import Progress

__all__ = ["COMMANDS"]

Command = TypeVar("Command", bound=Callable[..., Any])

_RUN = click.Path(exists=True, file_okay=False, path_type=Path)
_STEPS = capped("steps")


def _loss_bar() -> Callable[[Progress], None]:
    from tqdm import tqdm

    bar = tqdm(desc="train", unit="step", disable=None, leave=False, dynamic_ncols=True)

    def update(state: Progress) -> None:
        bar.total = state.steps
        bar.set_description(f"epoch {state.epoch}/{state.epochs}", refresh=False)
        bar.set_postfix(loss=f"{state.loss:.4f}", refresh=False)
        bar.update(state.step - bar.n)  # global steps: a resumed run starts part-way

    return update


@click.command()
@click.argument("dataset", type=INPUT_FILE)
@split_option()
@model_option()
@output_option("Run folder.", OUTPUT_FOLDER)
@click.option("--image-res", type=capped("image_side"), default=64, show_default=True, help="Square image side.")
@count_option("--latent", default=512, help="Latent size K.", cap="latent")
@training_options
@click.option("--steps", type=_STEPS, help="Optimizer steps in all, instead of --epochs (same seed, same weights).")
@click.option("--eval-every", type=_STEPS, help="Validate every N steps, and at the end  [default: once per epoch].")
@click.option("--checkpoint-every", type=_STEPS, help="Write last.pt every N steps too  [default: each validation].")
@model_device_option()
@click.option("--resume", is_flag=True, help="Continue the run in OUTPUT exactly where last.pt left it.")
@json_option("Print the run description as JSON.")
def train(dataset: Path, split_path: Path, output: Path, resume: bool, as_json: bool, **values: Any) -> None:
    """Train a reference network on the split's train part (Adam, lr 1e-4, batch 16, as the paper).

    Give --steps or --epochs (20; on --resume the run's own), not both. Writes OUTPUT/run.json, last.pt,
    best.pt (lowest val loss, else train loss), curves.csv and curves.png. Ctrl-C saves last.pt, exits 130.
    """
    from softprop_data.models.interrupts import interrupts_held, train_interrupted_line
    from softprop_data.models.train import TrainingInterrupted, summary_lines
    from softprop_data.models.train import train as train_run

    if click.get_current_context().get_parameter_source("epochs") is ParameterSource.DEFAULT:
        values["epochs"] = None  # 20 epochs, or --steps, or on --resume the run's own (both: refused, exit 2)
    try:
        run = train_run(dataset, split_path, output, train_config(**values), resume=resume, progress=_loss_bar())
    except (TrainingInterrupted, KeyboardInterrupt) as stopped:  # a second Ctrl-C may not cut the line short
        with interrupts_held():
            click.echo(train_interrupted_line(output, stopped), err=True)
            click.get_current_context().exit(130)
    print_json(run) if as_json else click.echo("\n".join(summary_lines(run, output)))


@click.command()
@click.argument("run", type=_RUN)
@click.argument("dataset", type=INPUT_FILE)
@split_option()
@output_option("Submission.", OUTPUT_FILE)
@part_option("The split part to predict.")
@count_option(
    "--points", default=10_000, help="Points per view (the whole body's, for a --target body run).", cap="points"
)
@count_option("--batch-size", default=16, help="Frames per forward pass.", cap="batch_size")
@click.option(
    "--checkpoint",
    type=click.Choice(["best", "last"]),
    default="best",
    show_default=True,
    help="best: the lowest validation loss; last: the final epoch.",
)
@model_device_option()
@overwrite_option()
@json_option("Print what was written as JSON.")
def predict(
    run: Path,
    dataset: Path,
    split_path: Path,
    output: Path,
    part: str,
    points: int,
    batch_size: int,
    checkpoint: str,
    device: str,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Predict every frame of a split part with RUN's network; write a submission `score` accepts."""
    from softprop_data.models.predict import predict as predict_run

    summary = predict_run(
        run,
        dataset,
        split_path,
        output,
        part=part,
        points=points,
        batch_size=batch_size,
        device=device,
        which=checkpoint,
        overwrite=overwrite,
        progress=progress("predict", None),
    )
    if as_json:
        print_json(summary.to_dict())
        return
    click.echo(
        f"{output}: {summary.method} predictions for {summary.frames} frames, {points} points per view, "
        f"{summary.runtime_ms_per_frame:.2f} ms/frame on {summary.hardware}"
    )


@click.command()
@click.argument("run", type=_RUN)
@click.option(
    "--points",
    "sizes",
    default="10000,14400,19600,25600,32400,40000",
    show_default=True,
    help="Comma-separated point counts to time.",
)
@model_device_option()
@click.option("--seconds", type=capped("bench_seconds"), default=1.0, show_default=True, help="Timing per size.")
@json_option("Print the rows and the memory figures as JSON.")
def bench(run: Path, sizes: str, device: str, seconds: float, as_json: bool) -> None:
    """Time RUN's network at batch 1 like the paper's Table II: Hz against decoded points."""
    from softprop_data.models.bench import bench_run

    report = bench_run(run, capped_list(sizes, "--points", "points"), device, min_seconds=seconds)
    if as_json:
        print_json(report.to_dict())
        return
    click.echo(f"{run}: {report.model}, batch 1, {report.views} decoder(s), {report.hardware}")
    click.echo(f"  {'points':>8}{'Hz':>10}{'ms/frame':>11}{'plain ms':>11}{'speed-up':>10}")
    for row in report.rows:
        plain = "" if row.plain_ms_per_frame is None else f"{row.plain_ms_per_frame:>11.2f}{row.speedup:>9.2f}x"
        click.echo(f"  {row.points:>8}{row.hz:>10.1f}{row.ms_per_frame:>11.2f}{plain}")
    knn = report.knn_stored_floats
    click.echo(f"  memory: {report.weights:,} weights" + (f" against KNN's {knn:,} stored floats" if knn else ""))


COMMANDS: list[click.Command] = [train, predict, bench]
