"""Commands: simulate a soft body (or a canonical preset), and run the demo end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from softprop_data.commands.common import (
    OUTPUT_FOLDER,
    capped,
    count_option,
    given_options,
    image_encoding_option,
    json_option,
    output_option,
    overwrite_option,
    print_json,
    progress,
    seed_option,
)
from softprop_data.limits import cap_problem
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.run import FORMATS
from softprop_data.simulate.simulator import DEFAULT_IMAGE_SIZE

__all__ = ["COMMANDS"]


class _Size(click.ParamType):  # type: ignore[type-arg]
    """WIDTHxHEIGHT in pixels, each side held to ``CAPS[cap]``."""

    name = "WxH"

    def __init__(self, cap: str) -> None:
        self.cap = cap

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> tuple[int, int]:
        if isinstance(value, tuple):
            return value
        parts = str(value).lower().split("x")
        if len(parts) != 2 or not all(part.isdigit() for part in parts):
            self.fail(f"{value!r} is not WIDTHxHEIGHT, e.g. 320x240", param, ctx)
        width, height = int(parts[0]), int(parts[1])
        for side, number in (("width", width), ("height", height)):
            problem = cap_problem(number, self.cap)
            if problem is not None:
                self.fail(f"{value}: the {side} {problem} (docs/reliability.md lists every cap)", param, ctx)
        return width, height


@click.command()
@click.option("--body", type=click.Choice(["balloon", "toy", "finger"]), help="Which soft body to simulate.")
@click.option(
    "--preset",
    type=click.Choice(list(PRESETS)),
    help="A canonical benchmark set (docs/presets.md): fixes body, frames, sessions and seed; "
    "rendering options given explicitly still override.",
)
@click.option(
    "--scale",
    type=click.FloatRange(0.0, 1.0, min_open=True),
    default=1.0,
    show_default=True,
    help="With --preset: the share of each session's frames, for a small version of the same set.",
)
@count_option("--frames", default=400, help="Frames over all sessions.", cap="frames")
@count_option("--sessions", default=4, help="Recording sessions, one operator each.", cap="sessions")
@seed_option("Same seed, same data.")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(list(FORMATS)),
    default="hdf5",
    show_default=True,
    help="hdf5: a softprop dataset of exactly synchronised frames; the others: the streams a rig records, "
    "with a mapping file.",
)
@output_option("Dataset file (hdf5) or export folder.")
@click.option(
    "--views",
    type=click.IntRange(1, 2),
    default=1,
    show_default=True,
    help="Outside depth cameras; two alternate frames.",
)
@click.option(
    "--image-size",
    type=capped("internal_image_side"),
    default=DEFAULT_IMAGE_SIZE,
    show_default=True,
    help="Internal camera images are SIZE x SIZE.",
)
@click.option(
    "--depth-size",
    type=_Size("depth_side"),
    default="320x240",
    show_default=True,
    help="Depth (and registered colour) image size.",
)
@click.option(
    "--fov-deg",
    type=click.FloatRange(30.0, 170.0),
    default=None,
    help="Horizontal field of view of the internal cameras (default: each body's own, 100 to 140).",
)
@image_encoding_option("How hdf5 output stores internal images.")
@click.option(
    "--truth",
    is_flag=True,
    help="hdf5: also store, inside the dataset (format 1.1), each frame's noiseless deformed body "
    "and each view's pixel classes (body / occluder / background); v2 presets always do.",
)
@click.option(
    "--fixed-cameras",
    is_flag=True,
    help="v2 presets only: keep each internal camera at its rest pose instead of riding its part (an ablation).",
)
@click.option(
    "--workers",
    type=capped("workers"),
    default=None,
    help="hdf5: CPUs to render sessions on, in worker processes (sometimes one process more, so that none "
    "idles at the end; the same bytes whatever the count)  [default: the usable CPUs]",
)
@overwrite_option()
@json_option("Print what was written as a JSON object.")
def simulate(
    body: str | None,
    preset: str | None,
    scale: float,
    frames: int,
    sessions: int,
    seed: int,
    fmt: str,
    output: Path,
    views: int,
    image_size: int,
    depth_size: tuple[int, int],
    fov_deg: float | None,
    image_encoding: str,
    truth: bool,
    fixed_cameras: bool,
    workers: int | None,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Simulate a soft body with internal cameras and outside depth cameras (or a canonical --preset)."""
    from softprop_data.simulate import simulate as run_simulation
    from softprop_data.simulate.parallel import usable_cpus
    from softprop_data.simulate.presets import Rendering, SimulationUsageError, requested_config

    rendering = Rendering(views=views, image_size=(image_size, image_size), depth_size=depth_size, fov_deg=fov_deg)
    given = given_options("body", "scale", "frames", "sessions", "seed", "fixed_cameras", *rendering)
    try:
        config = requested_config(
            preset,
            body=body,
            scale=scale,
            frames=frames,
            sessions=sessions,
            seed=seed,
            rendering=rendering,
            given=given,
            fixed_cameras=fixed_cameras,
        )
    except SimulationUsageError as error:
        raise click.UsageError(str(error)) from None
    written = run_simulation(
        config,
        output,
        fmt,  # type: ignore[arg-type]
        overwrite=overwrite,
        truth=truth,
        image_encoding=image_encoding,
        workers=usable_cpus() if workers is None else workers,
        progress=progress(f"simulate {config.body}", config.frames)
        if fmt == "hdf5"
        else progress(f"export {config.body}", None, "message"),
    )
    if as_json:
        print_json(
            {
                "output": str(written),
                "format": fmt,
                "body": config.body,
                "frames": config.frames,
                "sessions": config.sessions,
                "seed": config.seed,
                "preset": preset,
                "scale": scale if preset else None,
                "config_sha256": config.sha256(),
                "generation": config.generation,
                "truth": fmt == "hdf5" and (truth or config.generation == 2),
            }
        )
    else:
        named = f" (preset {preset}, scale {scale:g})" if preset else ""
        what = f"{config.frames} simulated {config.body} frames in {config.sessions} sessions"
        click.echo(f"{written}: {what}{named} ({fmt})")


@click.command()
@click.option(
    "-o",
    "--output",
    type=OUTPUT_FOLDER,
    default=Path("demo"),
    show_default=True,
    help="Folder for everything the demo writes.",
)
@click.option("--quick", is_flag=True, help="Small captures: finishes in well under 3 minutes.")
@overwrite_option("Redo every stage instead of resuming finished ones.")
def demo(output: Path, quick: bool, overwrite: bool) -> None:
    """Run the main job end to end on the simulator, printing a summary per stage."""
    from softprop_data.demo import run_demo

    run_demo(output, quick=quick, overwrite=overwrite, echo=click.echo, progress=progress)


COMMANDS: list[click.Command] = [simulate, demo]
