"""The house rules of docs/architecture.md, checked on the source: floors, private names, module sizes, writers.

Each package sits on a floor and may import only packages on lower floors (and a few named neighbours
on its own floor), so data flows one way: source -> records -> writer -> file -> split -> model ->
submission -> score -> leaderboard.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "softprop_data"
GENERATED = PACKAGE / "lcmtypes"

FLOORS: dict[str, int] = {
    "errors": 1,
    "_atomic": 1,
    "_open3d": 1,
    "_numba": 1,
    "textio": 1,
    "scheduler": 1,
    "metrics": 2,
    "records": 2,
    "lcmtypes": 2,
    "capture": 3,
    "format": 4,
    "converters": 5,
    "simulate": 5,
    "splits": 5,
    "features": 5,
    "scoring": 6,
    "baselines": 6,
    "models": 7,
    "leaderboard": 7,
    "figures": 7,
    "demo": 8,
    "commands": 8,
    "cli": 8,
}
NEIGHBOURS = {
    *((utility, "errors") for utility in ("_atomic", "_open3d", "textio", "scheduler")),
    ("splits", "simulate"),
    ("splits", "features"),
    ("baselines", "scoring"),
    ("commands", "demo"),
    ("cli", "commands"),
}
"""Same-floor imports that follow the data flow: the utilities raise the one error family, a split reads the
preset table and the thumbnail features, a baseline writes a submission, the commands call the demo."""

HDF5_WRITERS_OUTSIDE_FORMAT = {"scoring/submission.py", "scoring/labels.py"}
"""Submissions and hidden labels are the scoring floor's own file formats, not softprop datasets."""

MODULE_LINE_LIMIT = 500
COMMAND_LINE_LIMIT = 300


def _modules() -> list[Path]:
    return sorted(path for path in PACKAGE.rglob("*.py") if GENERATED not in path.parents)


def _top(path: Path) -> str:
    relative = path.relative_to(PACKAGE)
    return relative.parts[0].removesuffix(".py") if len(relative.parts) > 1 else relative.stem


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, imported names) of every softprop_data import in ``path``, lazy ones included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("softprop_data"):
                found.append((node.module, [alias.name for alias in node.names]))
        elif isinstance(node, ast.Import):
            found += [(alias.name, []) for alias in node.names if alias.name.startswith("softprop_data")]
    return found


def _target_package(module: str, names: list[str]) -> list[str]:
    parts = module.split(".")
    if len(parts) > 1:
        return [parts[1]]
    return names  # from softprop_data import x


@pytest.mark.parametrize("path", _modules(), ids=lambda path: str(path.relative_to(PACKAGE)))
def test_a_module_imports_only_lower_floors(path: Path) -> None:
    source = _top(path)
    if source == "__init__":
        return
    assert source in FLOORS, f"{source} has no floor in FLOORS (and docs/architecture.md)"
    for module, names in _imports(path):
        for target in _target_package(module, names):
            if target in ("__version__", "__init__") or target == source:
                continue
            assert target in FLOORS, f"{path.name} imports {module}.{target}, which has no floor"
            upward = FLOORS[target] > FLOORS[source]
            sideways = FLOORS[target] == FLOORS[source] and (source, target) not in NEIGHBOURS
            assert not (upward or sideways), f"{path.relative_to(PACKAGE)} ({source}) imports {module} ({target})"


@pytest.mark.parametrize("path", _modules(), ids=lambda path: str(path.relative_to(PACKAGE)))
def test_no_module_imports_another_packages_private_names(path: Path) -> None:
    source_package = path.relative_to(PACKAGE).parts[0]
    for module, names in _imports(path):
        parts = module.split(".")
        private = [name for name in names if name.startswith("_") and not name.startswith("__")]
        if len(parts) > 1 and parts[1] != source_package.removesuffix(".py"):
            assert not private, f"{path.relative_to(PACKAGE)} imports private {private} from {module}"


def test_no_module_imports_its_own_package_init() -> None:
    for path in _modules():
        relative = path.relative_to(PACKAGE)
        if len(relative.parts) < 2 or path.name == "__init__.py":
            continue
        own = "softprop_data." + ".".join(relative.parts[:-1])
        imported = {module for module, _ in _imports(path)}
        assert own not in imported, f"{relative} imports its own package {own}"


@pytest.mark.parametrize("path", _modules(), ids=lambda path: str(path.relative_to(PACKAGE)))
def test_modules_stay_short(path: Path) -> None:
    lines = len(path.read_text(encoding="utf-8").splitlines())
    in_cli = path.parent.name == "commands" or path.name == "cli.py"
    limit = COMMAND_LINE_LIMIT if in_cli else MODULE_LINE_LIMIT
    assert lines <= limit, f"{path.relative_to(PACKAGE)} has {lines} lines (limit {limit}): split it along a seam"


def test_only_format_opens_hdf5_files_for_writing() -> None:
    writing = re.compile(r"h5py\.File\([^)]*[\"'](w|a|r\+|x|w-)[\"']")
    for path in _modules():
        relative = path.relative_to(PACKAGE).as_posix()
        if relative.startswith("format/") or relative in HDF5_WRITERS_OUTSIDE_FORMAT:
            continue
        assert not writing.search(path.read_text(encoding="utf-8")), f"{relative} opens an HDF5 file for writing"


def test_every_package_on_a_floor_is_in_the_architecture_document() -> None:
    document = (PACKAGE.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = [name for name in FLOORS if f"`{name}" not in document]
    assert not missing, f"docs/architecture.md does not name {missing}"
