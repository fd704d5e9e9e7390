"""The house rules of docs/architecture.md, checked on the source: floors, private names, module sizes, writers,
and no import circles between modules.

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
    "limits": 1,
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


def _module_name(path: Path, package: Path) -> str:
    parts = [package.name, *path.relative_to(package).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, from the source: lazy imports and imports under
    ``TYPE_CHECKING`` count as much as the others. ``from a.b import c`` is an arrow to module ``a.b.c`` where
    there is one, else to ``a.b`` (its ``__init__``). The parent packages Python loads on the way are no arrows."""
    files = {_module_name(path, package): path for path in package.rglob("*.py") if GENERATED not in path.parents}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets |= {
                    f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in files else node.module
                    for alias in node.names
                }
            elif isinstance(node, ast.Import):
                targets |= {alias.name for alias in node.names}
        graph[name] = {target for target in targets if target in files and target != name}
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle per strongly connected group of modules, as ``[a, b, ..., a]`` (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        while work:
            module, targets = work[-1]
            target = next(targets, None)
            if target is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[module])
                if low[module] == index[module]:
                    group = stack[stack.index(module) :]
                    del stack[stack.index(module) :]
                    if len(group) > 1:
                        circles.append(_circle_through(graph, set(group)))
            elif target not in index:
                index[target] = low[target] = len(index)
                stack.append(target)
                work.append((target, iter(sorted(graph[target]))))
            elif target in stack:
                low[module] = min(low[module], index[target])
    return circles


def _circle_through(graph: dict[str, set[str]], group: set[str]) -> list[str]:
    """A shortest circle from the group's first module back to itself, along arrows inside the group."""
    start = min(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        module = frontier.pop(0)
        for target in sorted(graph[module] & group):
            if target == start:
                return [*paths[module], start]
            if target not in paths:
                paths[target] = [*paths[module], target]
                frontier.append(target)
    raise AssertionError(f"no circle through {start} in {sorted(group)}")


def test_no_modules_import_each_other_even_for_types_only() -> None:
    circles = import_circles(import_graph(PACKAGE))
    assert not circles, "import circles (give one side a callback or a Protocol): " + "; ".join(
        " -> ".join(circle) for circle in circles
    )


def test_the_circle_check_finds_a_circle_made_only_of_type_imports(tmp_path: Path) -> None:
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "first.py").write_text("from pkg.sub.second import B\n")
    (package / "sub" / "second.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import third\n"
    )
    (package / "third.py").write_text("def f():\n    import pkg.first\n")
    (package / "alone.py").write_text("from pkg.first import A\n")
    assert import_circles(import_graph(package)) == [["pkg.first", "pkg.sub.second", "pkg.third", "pkg.first"]]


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
