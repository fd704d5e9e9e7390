"""How a reliability test checks a refusal: the exit code, one line naming the path, and untouched inputs.

``refused(args, exit_code, names, inputs)`` runs the CLI in-process (click's runner, so a traceback
would surface as an exception) and asserts three things:

1. the exit status is ``exit_code`` (1 bad data, 2 bad usage);
2. stderr is exactly one line, starting ``error:``, naming every text in ``names`` (a path, a field);
3. every file under ``inputs`` is byte-identical afterwards (files and whole folders are hashed).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from pathlib import Path

from click.testing import CliRunner, Result

from softprop_data.cli import main

__all__ = ["fingerprint_inputs", "refused", "run_cli"]


def fingerprint_inputs(paths: Iterable[Path]) -> dict[str, str]:
    """sha256 of every file at or under ``paths`` (folders walked), keyed by path; links are not followed."""
    hashes = {}
    for path in paths:
        files = sorted(candidate for candidate in path.rglob("*") if candidate.is_file()) if path.is_dir() else [path]
        for file in files:
            if file.is_symlink() or not file.exists():
                hashes[str(file)] = "link or missing"
                continue
            hashes[str(file)] = hashlib.sha256(file.read_bytes()).hexdigest()
    return hashes


def run_cli(args: Sequence[str | Path]) -> Result:
    return CliRunner().invoke(main, [str(arg) for arg in args], catch_exceptions=False)


def refused(args: Sequence[str | Path], *, exit_code: int, names: Sequence[str | Path], inputs: Sequence[Path]) -> str:
    """Run ``args``, assert the refusal (see the module doc) and return the one line."""
    before = fingerprint_inputs(inputs)
    result = run_cli(args)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == exit_code, (result.exit_code, result.output, result.stderr)
    assert len(lines) == 1, f"expected one line on stderr, got {lines}"
    assert lines[0].startswith("error:") or lines[0].startswith("Error:"), lines[0]
    for name in names:
        assert str(name) in lines[0], f"{name} is not named in {lines[0]!r}"
    assert fingerprint_inputs(inputs) == before, "an input file changed"
    return lines[0]
