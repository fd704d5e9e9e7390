"""Commands on one softprop file: ``validate`` it, summarise it (``info``), ``migrate`` it to the current version.

FILE is checked by the library, not by click: a missing or unreadable file is bad data (exit 1).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from softprop_data.commands.common import (
    DATA_FILE,
    EXIT_BAD_DATA,
    OUTPUT_FILE,
    json_option,
    output_option,
    print_json,
)

__all__ = ["COMMANDS"]


@click.command()
@click.argument("file", type=DATA_FILE)
@json_option("Print a JSON object {valid, problems} instead of text.")
@click.option("--no-fingerprint", is_flag=True, help="Skip re-hashing the content (faster on large files).")
def validate(file: Path, as_json: bool, no_fingerprint: bool) -> None:
    """Check FILE against the softprop format; print every problem, one a line.

    Exits 0 when the file is valid and 1 when it is not.
    """
    from softprop_data.format.validate import validate as validate_file

    problems = validate_file(file, check_fingerprint=not no_fingerprint)
    if as_json:
        print_json({"file": str(file), "valid": not problems, "problems": [problem.to_dict() for problem in problems]})
    elif problems:
        for problem in problems:
            click.echo(str(problem))
    else:
        click.echo(f"{file}: valid softprop dataset")
    if problems:
        sys.exit(EXIT_BAD_DATA)


@click.command()
@click.argument("file", type=DATA_FILE)
@json_option("Print the summary as a JSON object.")
def info(file: Path, as_json: bool) -> None:
    """Summarise FILE: schema, body, cameras, views, sessions, totals, fingerprint, sizes."""
    from softprop_data.format.info import describe, summary_text

    summary = describe(file)
    if as_json:
        print_json(summary.to_dict())
    else:
        click.echo(summary_text(summary))


@click.command()
@click.argument("file", type=DATA_FILE)
@output_option("Where to write the migrated file (a new path).", OUTPUT_FILE)
def migrate(file: Path, output: Path) -> None:
    """Rewrite FILE, made under an older schema version, in the current version.

    A 1.0 file becomes 1.1: everything is copied, and views with visibility masks gain pixel classes.
    """
    from softprop_data.format.migrate import migrate as migrate_file

    result = migrate_file(file, output)
    click.echo(
        f"{result.destination}: migrated from {result.from_version} to {result.to_version} ({', '.join(result.steps)})"
    )


COMMANDS: list[click.Command] = [validate, info, migrate]
