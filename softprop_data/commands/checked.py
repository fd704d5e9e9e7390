"""Option types checked while the command line is read, before any work: capped numbers and output paths.

``capped(name)`` holds a number to ``softprop_data.limits.CAPS[name]`` (a one-line usage error naming the
option and the cap, exit 2). ``output_path(...)`` is the type of every option that names something a
command writes: the path is resolved (``new/../f.png`` is ``f.png``), refused where it cannot be made (a
file where a folder should be, a folder without write bits: ``OutputError``, exit 1), and the folders it
needs are noted so that the CLI removes those left empty when the command fails. The checks themselves
are the library's (``softprop_data._atomic``, ``softprop_data.limits``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from softprop_data._atomic import OutputFolders, check_output_folder, resolved_output
from softprop_data.limits import CAPS, MAX_LIST, cap_problem

__all__ = ["OUTPUT_FOLDERS", "capped", "capped_list", "output_folders", "output_path"]

OUTPUT_FOLDERS = "softprop_data.output_folders"
"""The key of the command's ``OutputFolders`` in ``click.Context.meta`` (shared by a command and its group)."""
_CAPS_NOTE = "docs/reliability.md lists every cap"


def _fail_outside(number: float, cap: str, kind: click.ParamType[Any, Any], param: Any, ctx: Any) -> None:
    problem = cap_problem(number, cap)
    if problem is not None:
        kind.fail(f"{number} {problem} ({_CAPS_NOTE})", param, ctx)


class _CappedInt(click.IntRange):
    """An integer in ``CAPS[cap]``; the help shows the range."""

    def __init__(self, cap: str) -> None:
        bounds = CAPS[cap]
        super().__init__(int(bounds.low), int(bounds.high))
        self.cap = cap

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = click.INT.convert(value, param, ctx)
        _fail_outside(number, self.cap, self, param, ctx)
        return number


class _CappedFloat(click.FloatRange):
    """A finite number in ``CAPS[cap]`` (0 excluded where the cap's range starts at 0)."""

    def __init__(self, cap: str) -> None:
        bounds = CAPS[cap]
        super().__init__(bounds.low, bounds.high, min_open=bounds.exclusive)
        self.cap = cap

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = click.FLOAT.convert(value, param, ctx)
        _fail_outside(number, self.cap, self, param, ctx)
        return number


def capped(cap: str) -> click.ParamType[Any, Any]:
    """The option type of a number held to ``CAPS[cap]``."""
    return _CappedInt(cap) if CAPS[cap].integer else _CappedFloat(cap)


def capped_list(value: str, option: str, cap: str) -> list[int]:
    """A comma-separated list of at most ``MAX_LIST`` integers, each in ``CAPS[cap]``; anything else is bad usage."""
    try:
        numbers = [int(part) for part in value.split(",") if part.strip()]
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a comma-separated list of integers", param_hint=option) from None
    if not numbers:
        raise click.BadParameter(f"{value!r}: give positive integers, e.g. 16,32,64", param_hint=option)
    if len(numbers) > MAX_LIST:
        raise click.BadParameter(
            f"{len(numbers)} values are over the cap of {MAX_LIST} ({_CAPS_NOTE})", param_hint=option
        )
    for number in numbers:
        problem = cap_problem(number, cap)
        if problem is not None:
            raise click.BadParameter(f"{number} {problem} ({_CAPS_NOTE})", param_hint=option)
    return numbers


def output_folders(ctx: click.Context) -> OutputFolders:
    """The command's ``OutputFolders`` (one for the whole command line)."""
    folders = ctx.meta.get(OUTPUT_FOLDERS)
    if not isinstance(folders, OutputFolders):
        folders = ctx.meta[OUTPUT_FOLDERS] = OutputFolders()
    return folders


class _Output(click.Path):
    """A path the command writes: resolved, checked where it can be made, its missing folders noted."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        path = resolved_output(Path(os.fsdecode(super().convert(value, param, ctx))))
        check_output_folder(path)
        if ctx is not None:
            output_folders(ctx).add(path)
        return path


def output_path(*, file_okay: bool = True, dir_okay: bool = True) -> click.ParamType[Any, Any]:
    """The type of an option naming an output: a file with ``dir_okay=False``, a folder with ``file_okay=False``."""
    return _Output(file_okay=file_okay, dir_okay=dir_okay, path_type=Path)
