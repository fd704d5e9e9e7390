"""What every command module shares: exit codes, path types, option decorators, JSON printing, progress bars.

Each option is written once here; a command passes only its own help text where the wording differs.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from softprop_data.commands.checked import capped, capped_list, output_path

__all__ = [
    "DATA_FILE",
    "EXIT_BAD_DATA",
    "EXIT_BAD_USAGE",
    "INPUT_FILE",
    "NEW_FILE",
    "OUTPUT_FILE",
    "OUTPUT_FOLDER",
    "STORE_DEFAULT",
    "capped",
    "capped_list",
    "count_option",
    "device_option",
    "finite_float",
    "given_options",
    "image_encoding_option",
    "json_option",
    "mapping_option",
    "output_option",
    "overwrite_option",
    "part_option",
    "print_json",
    "progress",
    "seed_option",
    "split_option",
    "store_option",
    "workers_option",
]

EXIT_BAD_DATA = 1
EXIT_BAD_USAGE = 2

F = TypeVar("F", bound=Callable[..., Any])

INPUT_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
"""An existing file (not a folder)."""
NEW_FILE = click.Path(dir_okay=False, path_type=Path)
"""A file path that may or may not exist yet (not a folder), that the command reads."""
OUTPUT_FILE = output_path(dir_okay=False)
"""A file the command writes: resolved and checked before any work (``commands.checked.output_path``)."""
OUTPUT_FOLDER = output_path(file_okay=False)
"""A folder the command writes (or replaces), checked the same way."""


def json_option(help: str) -> Callable[[F], F]:
    """``--json``: print a JSON object for scripts instead of text (bound to ``as_json``)."""
    return click.option("--json", "as_json", is_flag=True, help=help)


STORE_DEFAULT = "leaderboard/leaderboard.sqlite"
"""The leaderboard store, relative to the current directory (``leaderboard.DEFAULT_STORE``)."""


def store_option(help: str | None = None, *, written: bool = False) -> Callable[[F], F]:
    """``--store PATH``: the leaderboard store; ``written``: an output, made with its folder when missing."""
    where = "The SQLite store (relative to the current directory)"
    text = help or (f"{where}; made with its folder when missing." if written else f"{where}.")
    kind = OUTPUT_FILE if written else NEW_FILE
    return click.option("--store", type=kind, default=STORE_DEFAULT, show_default=True, help=text)


def overwrite_option(help: str = "Replace OUTPUT if it exists.") -> Callable[[F], F]:
    """``--overwrite``: replace an existing output instead of refusing it (exit 2)."""
    return click.option("--overwrite", is_flag=True, help=help)


def image_encoding_option(help: str) -> Callable[[F], F]:
    """``--image-encoding raw|png|jpeg`` for writers of internal images."""
    return click.option(
        "--image-encoding", type=click.Choice(["raw", "png", "jpeg"]), default="raw", show_default=True, help=help
    )


def workers_option(help: str, default: int = 2, cap: str = "workers") -> Callable[[F], F]:
    """``--workers N``: threads or processes, whatever the command parallelises over (held to ``CAPS[cap]``)."""
    return click.option("--workers", type=capped(cap), default=default, show_default=True, help=help)


def split_option(help: str = "The split manifest (softprop-data split).", required: bool = True) -> Callable[[F], F]:
    """``--split FILE``: an existing split manifest (bound to ``split_path``)."""
    return click.option("--split", "split_path", type=INPUT_FILE, required=required, help=help)


def part_option(help: str) -> Callable[[F], F]:
    """``--part NAME``: which part of the split (default ``test``)."""
    return click.option("--part", default="test", show_default=True, help=help)


def seed_option(help: str, minimum: int | None = 0) -> Callable[[F], F]:
    """``--seed N``: the same seed gives the same result."""
    kind: Any = click.INT if minimum is None else click.IntRange(min=minimum)
    return click.option("--seed", type=kind, default=0, show_default=True, help=help)


def print_json(value: Any) -> None:
    """Strict JSON on stdout: a NaN or infinite number is printed as ``null``, so every parser reads it."""
    from softprop_data.textio import dumps_strict

    click.echo(dumps_strict(value, indent=2, sort_keys=False))


def finite_float(low: float, high: float) -> Callable[[click.Context, click.Parameter, float], float]:
    """An option callback: a finite number in ``[low, high)``; NaN, infinities and others are bad usage."""

    def check(ctx: click.Context, param: click.Parameter, value: float) -> float:
        if not (math.isfinite(value) and low <= value < high):
            raise click.BadParameter(f"{value} is not a number in [{low:g}, {high:g})", ctx, param)
        return value

    return check


_DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?|mps")


def _device(ctx: click.Context, param: click.Parameter, value: str) -> str:
    if _DEVICE.fullmatch(value) is None:
        raise click.BadParameter(f"{value!r} is not auto, cpu, cuda, cuda:N or mps", ctx, param)
    return value


def device_option(help: str = "Where to run: auto, cpu, cuda, cuda:N or mps.") -> Callable[[F], F]:
    """``--device auto|cpu|cuda|cuda:N|mps`` (default ``auto``); anything else is bad usage (exit 2)."""
    return click.option("--device", default="auto", show_default=True, callback=_device, help=help)


def progress(description: str, total: int | None, unit: str = "frame") -> Callable[[int], None]:
    """A progress bar on stderr when it is a terminal; silent otherwise."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=description, unit=unit, disable=None, leave=False, dynamic_ncols=True)

    def advance(count: int) -> None:
        bar.update(count)

    return advance


def given_options(*names: str) -> frozenset[str]:
    """Which of the options ``names`` the user typed out (the others hold their defaults)."""
    from click.core import ParameterSource

    context = click.get_current_context()
    defaults = (None, ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP)
    return frozenset(name for name in names if context.get_parameter_source(name) not in defaults)


DATA_FILE = click.Path(dir_okay=False, path_type=Path)
"""A file that the library opens and checks itself: a missing one is bad data (exit 1), not bad usage."""


def output_option(help: str, kind: click.ParamType[Any, Any] | None = None) -> Callable[[F], F]:
    """``-o/--output PATH`` (required): what the command writes; ``kind`` narrows it (``OUTPUT_FILE``, ...).

    Every output type is ``commands.checked.output_path``: checked before any work, its new folders removed
    if the command fails.
    """
    return click.option("-o", "--output", type=kind or output_path(), required=True, help=help)


def count_option(*names: str, default: int, help: str, cap: str) -> Callable[[F], F]:
    """``--NAME N``: how many of something, held to ``softprop_data.limits.CAPS[cap]``, with its default shown."""
    return click.option(*names, type=capped(cap), default=default, show_default=True, help=help)


def mapping_option(help: str) -> Callable[[F], F]:
    """``--mapping FILE``: an existing mapping file (bound to ``mapping_path``)."""
    return click.option("--mapping", "mapping_path", type=INPUT_FILE, help=help)
