"""Command: ablate, the paper's Tables III and IV (torch, the ``[models]`` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from softprop_data.commands.common import (
    INPUT_FILE,
    OUTPUT_FOLDER,
    capped,
    capped_list,
    count_option,
    json_option,
    output_option,
    part_option,
    print_json,
    split_option,
)
from softprop_data.commands.model_options import (
    model_device_option,
    model_option,
    train_config,
    training_options,
)

__all__ = ["COMMANDS"]


@click.command()
@click.argument("dataset", type=INPUT_FILE)
@split_option()
@output_option("Folder.", OUTPUT_FOLDER)
@click.option("--image-res", "resolutions", default="16,32,64", show_default=True, help="Square sides to try.")
@click.option("--latent", "latents", default="32,64,128,256,512", show_default=True, help="Latent sizes to try.")
@model_option()
@training_options
@click.option("--steps", type=capped("steps"), help="Optimizer steps per setting, instead of --epochs.")
@model_device_option()
@part_option("The split part to score.")
@count_option(
    "--predict-points", default=10_000, help="Points per view decoded for scoring each setting.", cap="points"
)
@json_option("Print the rows as JSON.")
def ablate(
    dataset: Path,
    split_path: Path,
    output: Path,
    resolutions: str,
    latents: str,
    part: str,
    predict_points: int,
    as_json: bool,
    **values: Any,
) -> None:
    """Train one run per image resolution and per latent size; tables like the paper's III and IV.

    Give --steps (the same for every setting, reproducible) to keep it runnable on a CPU; --budget
    (minutes per run) stops on the clock instead, and is not reproducible.
    """
    from softprop_data.models.ablate import ablate as run_ablation
    from softprop_data.models.interrupts import ablation_interrupted_line, interrupts_held
    from softprop_data.models.train import TrainingInterrupted

    if click.get_current_context().get_parameter_source("epochs") is ParameterSource.DEFAULT:
        values["epochs"] = None  # 20 epochs, or --steps (both: refused, exit 2)
    base = train_config(**values)
    try:
        rows = run_ablation(
            dataset,
            split_path,
            output,
            base,
            resolutions=capped_list(resolutions, "--image-res", "image_side"),
            latents=capped_list(latents, "--latent", "latent"),
            part=part,
            points=predict_points,
            progress=lambda label: click.echo(f"training {label}", err=True),
        )
    except (TrainingInterrupted, KeyboardInterrupt):  # the run folders stay: say so, whole
        with interrupts_held():
            click.echo(ablation_interrupted_line(output), err=True)
            click.get_current_context().exit(130)
    if as_json:
        print_json(rows)
        return
    for table, title in (("image_res", "image resolution (Table III)"), ("latent", "latent size (Table IV)")):
        chosen = [row for row in rows if row["table"] == table]
        if chosen:
            click.echo(f"{title}: Hausdorff mm  mean  median  max")
            for row in chosen:
                click.echo(
                    f"  {row['setting']:>8}  {row['hausdorff_mean_mm']:8.2f}{row['hausdorff_median_mm']:8.2f}"
                    f"{row['hausdorff_max_mm']:8.2f}  ({row['steps']} steps)"
                )
    click.echo(f"{output / 'ablate.json'}")


COMMANDS: list[click.Command] = [ablate]
