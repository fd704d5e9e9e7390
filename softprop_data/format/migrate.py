"""``migrate``: bring a file written under an older major schema version up to the current one.

Migrations form a chain keyed by the major version they start from: a 0.x file runs the
0 -> 1 step, a future 1.x file would run 1 -> 2, and so on. Each step reads one file and writes
the next; every intermediate file is temporary, the result is validated, and only then
renamed onto the destination. Version 1 is the first release, so the chain is empty today;
``register_migration`` is how the step to 2.0 will be added.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from softprop_data._atomic import atomic_destination, refuse_same_file, temporary_sibling
from softprop_data.errors import MigrationError, SoftPropError
from softprop_data.format.hdf5 import attribute_text, open_hdf5
from softprop_data.format.schema import parse_version, supported_version
from softprop_data.format.versions import version_text

__all__ = ["Migration", "MigrationResult", "migrate", "migration_chain", "register_migration"]


@dataclass(frozen=True)
class Migration:
    """One step of the chain: turns a file of major version ``from_major`` into ``to_version``."""

    from_major: int
    to_version: str
    apply: Callable[[Path, Path], None]  # (source file, new file to create)
    description: str = ""


@dataclass(frozen=True)
class MigrationResult:
    source: Path
    destination: Path
    from_version: str
    to_version: str
    steps: tuple[str, ...]


_CHAIN: dict[int, Migration] = {}


def register_migration(step: Migration) -> None:
    """Add a step to the chain (one per starting major version)."""
    if step.from_major in _CHAIN:
        raise MigrationError(f"a migration from major version {step.from_major} is registered already")
    _CHAIN[step.from_major] = step


def unregister_migration(from_major: int) -> None:
    _CHAIN.pop(from_major, None)


def migration_chain(
    from_version: tuple[int, int, int], to_version: tuple[int, int, int] | None = None
) -> list[Migration]:
    """The steps that lead from ``from_version`` to ``to_version`` (default: the current version)."""
    target = to_version or supported_version()
    steps: list[Migration] = []
    major = from_version[0]
    while major < target[0]:
        step = _CHAIN.get(major)
        if step is None:
            raise MigrationError(
                f"no migration from schema major version {major} to {version_text(target)} is known; "
                "convert the original recordings again with softprop-data convert"
            )
        steps.append(step)
        major = parse_version(step.to_version)[0]
    return steps


def _file_version(path: Path) -> tuple[int, int, int]:
    with open_hdf5(path) as file:
        if attribute_text(file.attrs.get("schema", "")) != "softprop":
            raise MigrationError(f"{path}: /@schema is not 'softprop'; convert this file with softprop-data convert")
        text = attribute_text(file.attrs.get("schema_version", ""))
    try:
        return parse_version(text)
    except SoftPropError:
        raise MigrationError(
            f"{path}: /@schema_version {text!r} is not MAJOR.MINOR.PATCH; the file is damaged"
        ) from None


def migrate(source: str | os.PathLike[str], destination: str | os.PathLike[str]) -> MigrationResult:
    """Run the chain on ``source`` and write the validated result to ``destination`` atomically."""
    from softprop_data.format.validate import validate

    source_path, destination_path = Path(source), Path(destination)
    refuse_same_file(destination_path, [source_path], inside=False)
    version = _file_version(source_path)
    current = supported_version()
    if version[:2] > current[:2]:
        raise MigrationError(
            f"{source_path}: schema version {version_text(version)} is newer than this package; upgrade softprop-data"
        )
    if version[0] == current[0]:
        raise MigrationError(
            f"{source_path}: schema version {version_text(version)} is already readable as "
            f"{version_text(current)}; nothing to migrate"
        )
    try:
        steps = migration_chain(version)
    except MigrationError as error:
        raise MigrationError(f"{source_path}: {error}") from error
    with atomic_destination(destination_path) as final:
        current_file = source_path
        intermediates: list[Path] = []
        try:
            for number, step in enumerate(steps):
                target = final if number == len(steps) - 1 else temporary_sibling(destination_path)
                step.apply(current_file, target)
                if target != final:
                    intermediates.append(target)
                current_file = target
        finally:
            for path in intermediates:
                path.unlink(missing_ok=True)
        problems = validate(final)
        if problems:
            first = problems[0]
            raise MigrationError(
                f"{source_path}: the migrated file would not be valid ({first.location}: {first.message}); "
                "nothing was written, please report this with the file"
            )
    return MigrationResult(
        source=source_path,
        destination=destination_path,
        from_version=version_text(version),
        to_version=steps[-1].to_version,
        steps=tuple(step.description or f"{step.from_major}.x -> {step.to_version}" for step in steps),
    )
