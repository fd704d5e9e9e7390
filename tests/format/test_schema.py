"""The format document in schemas/ is what the code checks against, and it covers all the writer writes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import pytest

from softprop_data.format.schema import check_schema_document, load_schema, schema_directory, supported_version

REPOSITORY_SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def test_the_document_declares_every_shape_symbol_it_uses() -> None:
    assert check_schema_document(load_schema()) == []


def test_the_supported_version_is_the_newest_documents_version_and_1_0_is_kept() -> None:
    document = json.loads((REPOSITORY_SCHEMAS / "softprop-1.1.json").read_text())
    assert document["version"] == "1.1.0"
    assert supported_version() == (1, 1, 0)
    assert json.loads((REPOSITORY_SCHEMAS / "softprop-1.0.json").read_text())["version"] == "1.0.0"
    for name in ("softprop-1.0.json", "softprop-1.1.json"):
        assert schema_directory().joinpath(name).is_file()


def test_1_1_only_adds_optional_members_to_1_0() -> None:
    old, new = load_schema((1, 0, 0)), load_schema((1, 1, 0))
    added = {node.path: node for node in new.nodes}.keys() - {node.path for node in old.nodes}
    assert added == {
        "/sessions/{session}/truth",
        "/sessions/{session}/truth/vertices",
        "/sessions/{session}/truth/present",
        "/sessions/{session}/clouds/{view}/pixel_class",
    }
    assert not any(new.node(path).required for path in added if path.count("/") == 3 or path.endswith("pixel_class"))
    for node in old.nodes:
        assert (new.node(node.path).dtype, new.node(node.path).shape, new.node(node.path).required) == (
            node.dtype,
            node.shape,
            node.required,
        )


def _template_regex(template: str) -> re.Pattern[str]:
    pattern = re.sub(r"\\\{\w+\\\}", r"[^/]+", re.escape(template))
    return re.compile(f"^{pattern}$")


@pytest.mark.parametrize("with_1_1_members", [False, True])
def test_every_group_dataset_and_attribute_the_writer_makes_is_documented(
    dataset_path: Path, tmp_path: Path, with_1_1_members: bool
) -> None:
    if with_1_1_members:
        from format.builders_1_1 import write_1_1

        dataset_path = tmp_path / "1.1.h5"
        write_1_1(dataset_path)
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
