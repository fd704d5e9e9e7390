"""The ``softprop-data`` command line: parse arguments, call the library, print.

Bad data (any ``SoftPropError``) prints one line and exits 1; bad usage exits 2 (click).
"""

from __future__ import annotations

import sys
from typing import Any

import click

from softprop_data import commands
from softprop_data.errors import OutputExistsError, SoftPropError

EXIT_BAD_DATA = 1
EXIT_BAD_USAGE = 2


class _Group(click.Group):
    """Turns library errors into one line on stderr and exit status 1, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except OutputExistsError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_USAGE)
        except SoftPropError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_DATA)
        except KeyboardInterrupt:
            click.echo("interrupted; nothing was written", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="softprop-data", prog_name="softprop-data")
def main() -> None:
    """Soft-robot proprioception datasets: simulate, convert, register, validate, inspect."""


def _add_command_modules() -> None:
    """Commands that live in their own modules under ``softprop_data.commands``."""
    for command in commands.COMMANDS:
        main.add_command(command)


_add_command_modules()

if __name__ == "__main__":
    main()
