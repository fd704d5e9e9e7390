"""The ``softprop-data`` command line: parse arguments, call the library, print.

Bad data (any ``SoftPropError``) prints one line and exits 1; bad usage (click's own usage errors,
``OutputExistsError`` and ``UsageError``) prints one line and exits 2, and so does a command that needs an
optional extra that is not installed (torch, for train, predict, bench and ablate). A command that fails
removes the folders it made for its outputs and left empty (``commands.checked.output_folders``).
"""

from __future__ import annotations

import sys
from typing import Any, NoReturn

import click

from softprop_data import commands
from softprop_data.commands.checked import output_folders
from softprop_data.errors import OutputExistsError, SoftPropError, UsageError

EXIT_BAD_DATA = 1
EXIT_BAD_USAGE = 2
PROGRAM = "softprop-data"
EXTRAS = {"torch": "models"}
"""Optional dependencies, by top-level module, and the extra that installs each."""


def usage_line(error: click.UsageError) -> str:
    """click's usage error on one line, pointing at the command's ``--help``."""
    message = " ".join(error.format_message().split())
    words = error.ctx.command_path.split()[1:] if error.ctx is not None else []
    return f"error: {message} (see '{' '.join([PROGRAM, *words, '--help'])}')"


def missing_extra_line(error: ModuleNotFoundError, ctx: click.Context) -> str | None:
    """One line for a missing optional dependency, or None when ``error`` is about another module."""
    module = (error.name or "").split(".")[0]
    if module not in EXTRAS:
        return None
    command = " ".join([PROGRAM, *([ctx.invoked_subcommand] if ctx.invoked_subcommand else [])])
    return (
        f"error: {command} needs {module}, which is not installed here; "
        f"install it with pip install 'softprop-data[{EXTRAS[module]}]' (make test and make demo do)"
    )


def _bad_usage(error: click.UsageError) -> NoReturn:
    if isinstance(error, click.exceptions.NoArgsIsHelpError):
        error.show()
    else:
        click.echo(usage_line(error), err=True)
    sys.exit(EXIT_BAD_USAGE)


class _Group(click.Group):
    """Turns library errors and click's usage errors into one line on stderr, never a traceback."""

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        try:
            return super().make_context(*args, **kwargs)
        except click.UsageError as error:
            _bad_usage(error)

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return self._invoke_one_line(ctx)
        except BaseException as error:
            if _failed(error):
                output_folders(ctx).remove_empty()
            raise

    def _invoke_one_line(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except click.UsageError as error:
            _bad_usage(error)
        except (OutputExistsError, UsageError) as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_USAGE)
        except SoftPropError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_DATA)
        except ModuleNotFoundError as error:
            line = missing_extra_line(error, ctx)
            if line is None:
                raise
            click.echo(line, err=True)
            sys.exit(EXIT_BAD_USAGE)
        except KeyboardInterrupt:
            click.echo("interrupted; nothing was written", err=True)
            sys.exit(130)


def _failed(error: BaseException) -> bool:
    """Whether ``error`` ends the command in failure (an exit with status 0 is a success)."""
    if isinstance(error, SystemExit):
        return error.code not in (0, None)
    if isinstance(error, click.exceptions.Exit):
        return error.exit_code != 0
    return True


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
