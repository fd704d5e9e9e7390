"""The format document in schemas/ is what the code checks against, and it covers all the writer writes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py

from softprop_data.format.schema import check_schema_document, load_schema, schema_directory, supported_version

REPOSITORY_SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def test_the_document_declares_every_shape_symbol_it_uses() -> None:
    assert check_schema_document(load_schema()) == []


def test_the_supported_version_is_the_documents_version() -> None:
    document = json.loads((REPOSITORY_SCHEMAS / "softprop-1.0.json").read_text())
    assert document["version"] == "1.0.0"
    assert supported_version() == (1, 0, 0)
    assert schema_directory().joinpath("softprop-1.0.json").is_file()


def _template_regex(template: str) -> re.Pattern[str]:
    pattern = re.sub(r"\\\{\w+\\\}", r"[^/]+", re.escape(template))
    return re.compile(f"^{pattern}$")


def test_every_group_dataset_and_attribute_the_writer_makes_is_documented(dataset_path: Path) -> None:
    schema = load_schema()
    templates = [(node, _template_regex(node.path)) for node in schema.nodes]

    def documented(path: str) -> object:
        return next((node for node, regex in templates if regex.match(path)), None)

    undocumented = []
    with h5py.File(dataset_path) as file:
        objects = {"/": file}
        file.visititems(lambda name, item: objects.setdefault("/" + name, item))
        for path, item in objects.items():
            node = documented(path)
            if node is None:
                undocumented.append(path)
                continue
            names = {attribute.name for attribute in node.attributes}
            undocumented += [f"{path}@{name}" for name in item.attrs if name not in names]
    assert undocumented == []


def test_the_prose_spec_mentions_every_documented_path() -> None:
    prose = (REPOSITORY_SCHEMAS / "README.md").read_text()

    def mentioned(path: str) -> bool:
        return f"`{path}`" in prose or f"`{path.rsplit('/', 1)[1]}`" in prose

    assert [node.path for node in load_schema().nodes if node.path != "/" and not mentioned(node.path)] == []
