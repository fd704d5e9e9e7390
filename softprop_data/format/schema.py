"""The machine-readable format documents in ``schemas/``, loaded for the code that checks files.

The JSON document is the source of truth for which groups, datasets and attributes exist,
their dtypes, shapes, units and whether they are required. Path templates hold placeholders
(``{session}``, ``{camera}``, ``{view}``) that stand for any member name.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from softprop_data.errors import SchemaError

__all__ = [
    "AttributeSpec",
    "DimensionSpec",
    "FormatSchema",
    "NodeSpec",
    "Variant",
    "check_schema_document",
    "load_schema",
    "parse_dimension",
    "parse_version",
    "reading_schema",
    "schema_directory",
    "supported_version",
]

SCHEMA_NAME = "softprop"


def parse_version(text: str) -> tuple[int, int, int]:
    """Parse ``MAJOR.MINOR.PATCH``; raise ``SchemaError`` for anything else."""
    match = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)", text.strip())
    if match is None:
        raise SchemaError(f"schema version {text!r} is not MAJOR.MINOR.PATCH")
    major, minor, patch = (int(part) for part in match.groups())
    return major, minor, patch


@dataclass(frozen=True)
class AttributeSpec:
    name: str
    dtype: str
    required: bool
    description: str
    const: Any = None
    enum: tuple[str, ...] | None = None
    pattern: str | None = None
    positive: bool = False
    units: str | None = None


@dataclass(frozen=True)
class Variant:
    when: dict[str, str]
    dtype: str
    shape: tuple[int | str, ...]


@dataclass(frozen=True)
class NodeSpec:
    path: str
    kind: str  # "group" or "dataset"
    required: bool
    description: str
    dtype: str | None = None
    shape: tuple[int | str, ...] | None = None
    units: str | None = None
    attributes: tuple[AttributeSpec, ...] = ()
    variants: tuple[Variant, ...] = ()
    binds: tuple[str, ...] = ()
    finite: bool = False
    positive: bool = False
    rigid: bool = False
    rigid_where: str | None = None
    increasing: bool = False

    @property
    def parent_template(self) -> str:
        parent = self.path.rsplit("/", 1)[0]
        return parent or "/"

    @property
    def placeholders(self) -> tuple[str, ...]:
        return tuple(re.findall(r"\{(\w+)\}", self.path))

    def concrete(self, names: dict[str, str]) -> str:
        return self.path.format(**names)

    def variant_for(self, attributes: dict[str, Any]) -> Variant | None:
        for variant in self.variants:
            if all(attributes.get(key) == value for key, value in variant.when.items()):
                return variant
        return None


@dataclass(frozen=True)
class DimensionSpec:
    name: str
    description: str
    scope: tuple[str, ...]


@dataclass(frozen=True)
class FormatSchema:
    version: str
    conventions: dict[str, str]
    dimensions: dict[str, DimensionSpec]
    nodes: tuple[NodeSpec, ...]
    source: Path = field(compare=False)

    @property
    def version_tuple(self) -> tuple[int, int, int]:
        return parse_version(self.version)

    def node(self, path: str) -> NodeSpec:
        for node in self.nodes:
            if node.path == path:
                return node
        raise KeyError(path)

    def children(self, template: str) -> list[NodeSpec]:
        return [node for node in self.nodes if node.path != "/" and node.parent_template == template]

    def attribute(self, path: str, name: str) -> AttributeSpec:
        for attribute in self.node(path).attributes:
            if attribute.name == name:
                return attribute
        raise KeyError(f"{path}@{name}")


def schema_directory() -> Path:
    """Where the format documents live: inside the wheel, or the repository's ``schemas/``."""
    packaged = Path(str(resources.files("softprop_data"))) / "schemas"
    if packaged.is_dir():
        return packaged
    repository = Path(__file__).resolve().parents[2] / "schemas"
    if repository.is_dir():
        return repository
    raise SchemaError(f"format documents not found in {packaged} or {repository}; reinstall softprop-data")


def _shape(raw: list[int | str] | None) -> tuple[int | str, ...] | None:
    return None if raw is None else tuple(raw)


def _attribute(raw: dict[str, Any]) -> AttributeSpec:
    enum = raw.get("enum")
    return AttributeSpec(
        name=raw["name"],
        dtype=raw["dtype"],
        required=bool(raw["required"]),
        description=raw.get("description", ""),
        const=raw.get("const"),
        enum=None if enum is None else tuple(enum),
        pattern=raw.get("pattern"),
        positive=bool(raw.get("positive", False)),
        units=raw.get("units"),
    )


def _node(raw: dict[str, Any]) -> NodeSpec:
    return NodeSpec(
        path=raw["path"],
        kind=raw["kind"],
        required=bool(raw["required"]),
        description=raw.get("description", ""),
        dtype=raw.get("dtype"),
        shape=_shape(raw.get("shape")),
        units=raw.get("units"),
        attributes=tuple(_attribute(item) for item in raw.get("attributes", ())),
        variants=tuple(
            Variant(when=dict(item["when"]), dtype=item["dtype"], shape=tuple(item["shape"]))
            for item in raw.get("variants", ())
        ),
        binds=tuple(raw.get("binds", ())),
        finite=bool(raw.get("finite", False)),
        positive=bool(raw.get("positive", False)),
        rigid=bool(raw.get("rigid", False)),
        rigid_where=raw.get("rigid_where"),
        increasing=bool(raw.get("increasing", False)),
    )


def _parse(document: dict[str, Any], source: Path) -> FormatSchema:
    if document.get("schema") != SCHEMA_NAME:
        raise SchemaError(f"{source}: not a softprop format document; reinstall softprop-data")
    dimensions = {
        name: DimensionSpec(name=name, description=spec["description"], scope=tuple(spec["scope"]))
        for name, spec in document["dimensions"].items()
    }
    return FormatSchema(
        version=document["version"],
        conventions=dict(document["conventions"]),
        dimensions=dimensions,
        nodes=tuple(_node(item) for item in document["nodes"]),
        source=source,
    )


@functools.cache
def _load_all() -> dict[tuple[int, int, int], FormatSchema]:
    schemas: dict[tuple[int, int, int], FormatSchema] = {}
    for path in sorted(schema_directory().glob(f"{SCHEMA_NAME}-*.json")):
        with path.open(encoding="utf-8") as handle:
            parsed = _parse(json.load(handle), path)
        schemas[parsed.version_tuple] = parsed
    if not schemas:
        raise SchemaError(f"{schema_directory()}: no {SCHEMA_NAME}-*.json; reinstall softprop-data")
    return schemas


def supported_version() -> tuple[int, int, int]:
    """The newest format version this package reads and writes."""
    return max(_load_all())


def load_schema(version: tuple[int, int, int] | None = None) -> FormatSchema:
    """The format document for ``version`` (default: the newest); match on major.minor."""
    schemas = _load_all()
    if version is None:
        return schemas[max(schemas)]
    for known, schema in sorted(schemas.items(), reverse=True):
        if known[:2] == version[:2]:
            return schema
    raise SchemaError(f"no format document for schema version {'.'.join(map(str, version))}")


def reading_schema(version: tuple[int, int, int]) -> FormatSchema:
    """The document a file of ``version`` is checked against: the newest of its major version.

    Minor versions only add optional members, so the newest document of a major version describes
    every file of that major version (a 1.0 file is checked against 1.1, which it satisfies).
    """
    same_major = [known for known in _load_all() if known[0] == version[0]]
    return _load_all()[max(same_major)] if same_major else load_schema(version)


def parse_dimension(symbol: str) -> tuple[str, int]:
    """A shape symbol of the document, ``N`` or ``N+1``: the dimension's name and what is added to it."""
    match = re.fullmatch(r"(\w+?)(?:\+(\d+))?", symbol)
    if match is None:
        raise ValueError(f"bad dimension {symbol!r} in the format document")
    return match.group(1), int(match.group(2) or 0)


def check_schema_document(schema: FormatSchema) -> list[str]:
    """Internal consistency of a format document: every shape symbol is a declared dimension."""
    issues = []
    for node in schema.nodes:
        shapes = [node.shape] + [variant.shape for variant in node.variants]
        for shape in shapes:
            for symbol in shape or ():
                if isinstance(symbol, str) and parse_dimension(symbol)[0] not in schema.dimensions:
                    issues.append(f"{node.path}: shape symbol {symbol!r} is not declared under dimensions")
    return issues
