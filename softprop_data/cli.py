"""The ``softprop-data`` command line: parse arguments, call the library, print.

Bad data (any ``SoftPropError``) prints one line and exits 1; bad usage exits 2 (click).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from softprop_data.errors import SoftPropError

EXIT_BAD_DATA = 1


class _Group(click.Group):
    """Turns library errors into one line on stderr and exit status 1, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except SoftPropError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_DATA)
        except KeyboardInterrupt:
            click.echo("interrupted; nothing was written", err=True)
            sys.exit(130)


def _print_json(value: Any) -> None:
    click.echo(json.dumps(value, indent=2, sort_keys=False))


ExistingFile = click.Path(exists=False, dir_okay=False, path_type=Path)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="softprop-data", prog_name="softprop-data")
def main() -> None:
    """Soft-robot proprioception datasets: convert, check, split, score."""


@main.command()
@click.argument("file", type=ExistingFile)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON object {valid, problems} instead of text.")
@click.option("--no-fingerprint", is_flag=True, help="Skip re-hashing the content (faster on large files).")
def validate(file: Path, as_json: bool, no_fingerprint: bool) -> None:
    """Check FILE against the softprop format; print every problem, one a line.

    Exits 0 when the file is valid and 1 when it is not.
    """
    from softprop_data.format.validate import validate as validate_file

    problems = validate_file(file, check_fingerprint=not no_fingerprint)
    if as_json:
        _print_json({"file": str(file), "valid": not problems, "problems": [problem.to_dict() for problem in problems]})
    elif problems:
        for problem in problems:
            click.echo(str(problem))
    else:
        click.echo(f"{file}: valid softprop dataset")
    if problems:
        sys.exit(EXIT_BAD_DATA)


@main.command()
@click.argument("file", type=ExistingFile)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as a JSON object.")
def info(file: Path, as_json: bool) -> None:
    """Summarise FILE: schema, body, cameras, views, sessions, totals, fingerprint, sizes."""
    from softprop_data.format.info import describe, summary_text

    summary = describe(file)
    if as_json:
        _print_json(summary.to_dict())
    else:
        click.echo(summary_text(summary))


@main.command()
@click.argument("file", type=ExistingFile)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Where to write the migrated file (a new path).",
)
def migrate(file: Path, output: Path) -> None:
    """Rewrite FILE, made under an older major schema version, in the current version."""
    from softprop_data.format.migrate import migrate as migrate_file

    result = migrate_file(file, output)
    click.echo(
        f"{result.destination}: migrated from {result.from_version} to {result.to_version} ({', '.join(result.steps)})"
    )


if __name__ == "__main__":
    main()
