"""``migrate``: bring a file written under an older schema version up to the current one.

Migrations form a chain keyed by the version they start from: a major step (``from_minor`` None)
takes any x.y file of its major version to the next major (a 0.x file runs 0 -> 1, a future 1.x
file 1 -> 2); a minor step takes one x.y to a later minor version of the same major and adds what
the newer version can make of the old file (1.0 -> 1.1: pixel classes from the visibility masks,
``migrate_1_1``). A file of an older minor version with no step is readable as it is. Each step
reads one file and writes the next; every intermediate file is temporary, the result is
validated, and only then renamed onto the destination.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from softprop_data._atomic import atomic_destination, refuse_same_file, temporary_sibling
from softprop_data.errors import MigrationError, SoftPropError
from softprop_data.format.hdf5 import attribute_text, open_hdf5
from softprop_data.format.migrate_1_1 import TO_VERSION as VERSION_1_1
from softprop_data.format.migrate_1_1 import add_pixel_classes
from softprop_data.format.schema import parse_version, supported_version
from softprop_data.format.versions import version_text

__all__ = ["Migration", "MigrationResult", "migrate", "migration_chain", "register_migration"]


@dataclass(frozen=True)
class Migration:
    """One step of the chain: turns a file of ``from_major`` (and ``from_minor``, None: any) into ``to_version``."""

    from_major: int
    to_version: str
    apply: Callable[[Path, Path], None]  # (source file, new file to create)
    description: str = ""
    from_minor: int | None = None

    @property
    def key(self) -> tuple[int, int | None]:
        return (self.from_major, self.from_minor)


@dataclass(frozen=True)
class MigrationResult:
    source: Path
    destination: Path
    from_version: str
    to_version: str
    steps: tuple[str, ...]


_CHAIN: dict[tuple[int, int | None], Migration] = {}


def register_migration(step: Migration) -> None:
    """Add a step to the chain (one per starting major version, or major.minor version)."""
    if step.key in _CHAIN:
        start = step.from_major if step.from_minor is None else f"{step.from_major}.{step.from_minor}"
        raise MigrationError(f"a migration from version {start} is registered already")
    _CHAIN[step.key] = step


def unregister_migration(from_major: int, from_minor: int | None = None) -> None:
    _CHAIN.pop((from_major, from_minor), None)


def migration_chain(
    from_version: tuple[int, int, int], to_version: tuple[int, int, int] | None = None
) -> list[Migration]:
    """The steps that lead from ``from_version`` to ``to_version`` (default: the current version)."""
    target = to_version or supported_version()
    steps: list[Migration] = []
    current = from_version
    while current[:2] < target[:2]:
        step = _CHAIN.get((current[0], current[1])) or _CHAIN.get((current[0], None))
        if step is None and current[0] == target[0]:
            break  # an older minor version of the target's major is readable as it is
        reached = None if step is None else parse_version(step.to_version)
        if step is None or reached is None or reached[:2] <= current[:2] or reached[:2] > target[:2]:
            raise MigrationError(
                f"no migration from schema major version {current[0]} to {version_text(target)} is known; "
                "convert the original recordings again with softprop-data convert"
            )
        steps.append(step)
        current = reached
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
    try:
        steps = migration_chain(version)
    except MigrationError as error:
        raise MigrationError(f"{source_path}: {error}") from error
    if not steps:
        state = "is current" if version[:2] == current[:2] else f"is readable as {version_text(current)}"
        raise MigrationError(f"{source_path}: schema version {version_text(version)} {state}; nothing to migrate")
    if version[0] == current[0]:  # a minor step: the file must be valid under its own version first
        problems = validate(source_path, check_fingerprint=False)
        if problems:
            raise MigrationError(
                f"{source_path}: is not a valid softprop file ({problems[0].location}: {problems[0].message}); "
                f"fix it (softprop-data validate {source_path} lists every problem) before migrating"
            )
    with atomic_destination(destination_path) as final:
        current_file = source_path
        intermediates: list[Path] = []
        try:
            for number, step in enumerate(steps):
                target = final if number == len(steps) - 1 else temporary_sibling(destination_path)
                if target != final:
                    intermediates.append(target)  # before the step runs, so a failed step leaves nothing
                step.apply(current_file, target)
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


register_migration(
    Migration(
        1,
        VERSION_1_1,
        add_pixel_classes,
        "1.0 -> 1.1: pixel classes from the visibility masks (body where visible, unknown elsewhere)",
        from_minor=0,
    )
)
