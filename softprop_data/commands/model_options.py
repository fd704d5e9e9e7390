"""Options shared by the model commands (train, ablate, bench, predict): one definition each."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import click

from softprop_data.commands.common import capped, count_option, device_option, seed_option, workers_option

if TYPE_CHECKING:
    from softprop_data.models.train import TrainConfig

__all__ = ["model_device_option", "model_option", "train_config", "training_options"]

Command = TypeVar("Command", bound=Callable[..., Any])


def model_device_option() -> Callable[[Command], Command]:
    return device_option("auto (CUDA when present), cpu, cuda, cuda:N or mps.")


def model_option() -> Callable[[Command], Command]:
    return click.option(
        "--model",
        type=click.Choice(["deepsoro", "foldingnet", "residual"]),
        default="deepsoro",
        show_default=True,
        help="deepsoro: the improved decoder p = f(l(g) + c); foldingnet: the original, for comparison; residual: "
        "p = g + f(l(g) + c) from the body's rest surface (needs --target body), starting as the rest shape.",
    )


def training_options(function: Command) -> Command:
    options = [
        count_option("--epochs", default=20, help="Epochs at most.", cap="epochs"),
        click.option(
            "--budget",
            "budget_minutes",
            type=capped("budget_minutes"),
            default=None,
            help="Stop after this many minutes (per run); not reproducible: stops on the clock.",
        ),
        count_option("--batch-size", default=16, help="Frames per training step.", cap="batch_size"),
        click.option(
            "--lr",
            "learning_rate",
            type=capped("learning_rate"),
            default=1e-4,
            show_default=True,
            help="Adam learning rate.",
        ),
        count_option(
            "--points",
            default=1024,
            help="Training points per view (prototype and ground-truth samples); with --target body, the whole "
            "body's prototype points and each view's ground-truth samples.",
            cap="points",
        ),
        click.option(
            "--prototype",
            type=click.Choice(["grid", "half-cylinder", "body"]),
            default=None,
            help="What the decoders fold: the paper's planar grid, a half cylinder, or the dataset's /body  "
            "[default: grid; body with --model residual, the only one it takes].",
        ),
        click.option(
            "--target",
            type=click.Choice(["views", "body"]),
            default="views",
            show_default=True,
            help="views: a decoder per external view (the paper's); body: one decoder, the whole body in the "
            "body frame, trained with a visibility-aware loss and written as /views/all.",
        ),
        click.option(
            "--supervision",
            type=click.Choice(["clouds", "truth"]),
            default="clouds",
            show_default=True,
            help="clouds: the views' partial clouds (the paper's); truth: area samples of each training frame's "
            "noiseless truth surface (needs --target body and a dataset with truth).",
        ),
        seed_option("Seeds the weights, shuffling and point samples.", minimum=None),
        workers_option("DataLoader workers.", default=0, cap="loader_workers"),
    ]
    for option in reversed(options):
        function = option(function)
    return function


def train_config(image_res: int = 64, latent: int = 512, **values: Any) -> TrainConfig:
    """The training options, named as ``TrainConfig``'s fields, and the square image side."""
    from softprop_data.models.train import TrainConfig

    return TrainConfig(image_size=(image_res, image_res), latent=latent, **values)
