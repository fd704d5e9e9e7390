"""The ``--scheduler`` option that ``convert`` and ``score`` share: checked here, run by ``softprop_data.scheduler``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import click

__all__ = ["scheduler_option"]

F = TypeVar("F", bound=Callable[..., Any])

SCHEDULER_HELP = (
    "Where the work runs: local (this process and its thread pool), dask (a local cluster of --workers "
    "processes for this run) or dask://HOST:PORT (a running Dask cluster that sees the same files)."
)


def _check(ctx: click.Context, param: click.Parameter, value: str) -> str:
    from softprop_data.scheduler import SchedulerError, parse_scheduler

    try:
        return str(parse_scheduler(value))
    except SchedulerError as error:
        raise click.BadParameter(str(error), ctx, param) from None


def scheduler_option(what: str) -> Callable[[F], F]:
    """``--scheduler local|dask|dask://HOST:PORT``, validated; a bad value is a usage error (exit 2)."""
    return click.option(
        "--scheduler",
        default="local",
        show_default=True,
        metavar="local|dask|dask://HOST:PORT",
        callback=_check,
        help=f"{SCHEDULER_HELP} {what}",
    )
