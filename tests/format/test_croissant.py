"""`card`: the Croissant 1.0 JSON-LD description of a softprop file, checked with mlcroissant's validator."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import mlcroissant
import pytest
from builders import header, make_frames
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.errors import OutputExistsError
from softprop_data.format import DatasetWriter, SessionInfo
from softprop_data.format.croissant import CROISSANT_CONTEXT, CardInfo, dataset_card, write_card
from softprop_data.format.reader import open_dataset

# The @context of the Croissant 1.0 example datasets (mlcommons/croissant, datasets/1.0/*/metadata.json).
PUBLISHED_1_0_CONTEXT: dict[str, Any] = {
    "@language": "en",
    "@vocab": "https://schema.org/",
    "citeAs": "cr:citeAs",
    "column": "cr:column",
    "conformsTo": "dct:conformsTo",
    "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/",
    "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"},
    "dct": "http://purl.org/dc/terms/",
    "examples": {"@id": "cr:examples", "@type": "@json"},
    "extract": "cr:extract",
    "field": "cr:field",
    "fileProperty": "cr:fileProperty",
    "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet",
    "format": "cr:format",
    "includes": "cr:includes",
    "isLiveDataset": "cr:isLiveDataset",
    "jsonPath": "cr:jsonPath",
    "key": "cr:key",
    "md5": "cr:md5",
    "parentField": "cr:parentField",
    "path": "cr:path",
    "recordSet": "cr:recordSet",
    "references": "cr:references",
    "regex": "cr:regex",
    "repeated": "cr:repeated",
    "replace": "cr:replace",
    "sc": "https://schema.org/",
    "separator": "cr:separator",
    "source": "cr:source",
    "subField": "cr:subField",
    "transform": "cr:transform",
}
# mlcroissant's JSON-LD parsing goes through an rdflib API that rdflib itself deprecates
pytestmark = pytest.mark.filterwarnings("ignore:ConjunctiveGraph is deprecated:DeprecationWarning")
LICENSE = "https://creativecommons.org/licenses/by/4.0/"
CITATION = "@inproceedings{wang2020deepsoro, title={Real-time Soft Body 3D Proprioception}, year={2020}}"


def write_with_metadata(path: Path, metadata: list[dict[str, Any]]) -> Path:
    """Two sessions (poses in the first, a colour-less second view) with the given session metadata."""
    with DatasetWriter(path, **header()) as writer:  # type: ignore[arg-type]
        for index, extra in enumerate(metadata):
            info = SessionInfo(f"s{index + 1:02d}", "free", operator=f"op{index}", date="2026-01-02", metadata=extra)
            writer.write_session(info, make_frames(index, 3, with_pose=index == 0))
    return path


def validated(card_path: Path) -> mlcroissant.Dataset:
    dataset = mlcroissant.Dataset(jsonld=card_path)
    assert not dataset.metadata.ctx.issues.errors
    return dataset


def test_a_card_with_licence_and_citation_validates_without_errors_or_warnings(
    dataset_path: Path, tmp_path: Path
) -> None:
    card = tmp_path / "croissant.json"
    result = write_card(dataset_path, card, CardInfo(license=LICENSE, citation=CITATION, version="1.0.0"))
    assert result.missing == ()
    dataset = validated(card)
    assert not dataset.metadata.ctx.issues.warnings
    assert dataset.metadata.license == [LICENSE]
    assert dataset.metadata.cite_as == CITATION


def test_the_sessions_are_inline_records_any_croissant_reader_lists(dataset_path: Path, tmp_path: Path) -> None:
    card = tmp_path / "croissant.json"
    write_card(dataset_path, card)
    records = list(validated(card).records("sessions"))
    with open_dataset(dataset_path) as dataset:
        expected = [(session.id, dataset.session_frame_count(session.id)) for session in dataset.sessions.values()]
    listed = [(record["sessions/id"], record["sessions/frames"]) for record in records]
    assert listed == expected


def test_the_card_describes_frames_images_and_clouds_with_the_files_hdf5_paths(dataset_path: Path) -> None:
    card = dataset_card(dataset_path)
    record_sets = {record_set["name"]: record_set for record_set in card["recordSet"]}
    assert {"frames", "images", "clouds"} <= set(record_sets)
    assert {field["name"] for field in record_sets["images"]["field"]} == {"frame_uid", "cam0", "cam1"}
    cloud_fields = {field["name"] for field in record_sets["clouds"]["field"]}
    assert {"kinect0/points", "kinect0/colors", "kinect0/visibility", "kinect1/points"} <= cloud_fields
    assert "kinect1/colors" not in cloud_fields  # the second view stores no colours
    with open_dataset(dataset_path) as dataset:
        for record_set in card["recordSet"]:
            for field in record_set["field"]:
                if "source" not in field:
                    continue
                column = field["source"]["extract"]["column"]
                paths = [column.replace("*", session) for session in dataset.sessions]
                assert any(path in dataset.file for path in paths), column


def test_the_card_holds_the_files_sha256_and_its_creation_date(dataset_path: Path) -> None:
    card = dataset_card(dataset_path)
    file_object = card["distribution"][0]
    assert file_object["sha256"] == hashlib.sha256(dataset_path.read_bytes()).hexdigest()
    assert file_object["encodingFormat"] == "application/x-hdf5"
    with open_dataset(dataset_path) as dataset:
        assert card["datePublished"] == dataset.attrs["created_utc"][:10]
        assert card["name"] == dataset.name


def test_licence_and_citation_come_from_the_sessions_metadata_when_every_session_agrees(tmp_path: Path) -> None:
    shared = {"license": LICENSE, "citation": CITATION}
    agreeing = dataset_card(write_with_metadata(tmp_path / "agree.h5", [shared, shared]))
    assert agreeing["license"] == LICENSE and agreeing["citeAs"] == CITATION
    result = write_card(write_with_metadata(tmp_path / "differ.h5", [shared, {}]), tmp_path / "card.json")
    differing = json.loads(result.path.read_text())
    assert "license" not in differing and "citeAs" not in differing
    assert {"license", "citeAs"} <= set(result.missing)


def test_what_the_caller_passes_overrides_the_files_metadata(tmp_path: Path) -> None:
    path = write_with_metadata(tmp_path / "data.h5", [{"license": "MIT"}])
    card = dataset_card(path, CardInfo(name="balloon-v1", license=LICENSE, content_url="https://example.org/b.h5"))
    assert card["name"] == "balloon-v1" and card["license"] == LICENSE
    assert card["distribution"][0]["contentUrl"] == "https://example.org/b.h5"


def test_the_context_is_the_published_croissant_1_0_context() -> None:
    from mlcroissant._src.core.rdf import make_context

    assert {key: CROISSANT_CONTEXT[key] for key in PUBLISHED_1_0_CONTEXT} == PUBLISHED_1_0_CONTEXT
    assert set(CROISSANT_CONTEXT) - set(PUBLISHED_1_0_CONTEXT) == {"equivalentProperty", "samplingRate"}
    assert make_context() == CROISSANT_CONTEXT  # what the validator treats as the standard context


def test_the_card_command_writes_the_card_and_names_what_it_left_out(dataset_path: Path, tmp_path: Path) -> None:
    output = tmp_path / "croissant.json"
    result = CliRunner().invoke(main, ["card", str(dataset_path), "-o", str(output)])
    assert result.exit_code == 0, result.output
    assert "license" in result.output and "--license" in result.output
    validated(output)
    again = CliRunner().invoke(main, ["card", str(dataset_path), "-o", str(output), "--license", "MIT", "--json"])
    assert again.exit_code == 2 and "--overwrite" in again.output
    replaced = CliRunner().invoke(
        main, ["card", str(dataset_path), "-o", str(output), "--license", "MIT", "--json", "--overwrite"]
    )
    assert replaced.exit_code == 0, replaced.output
    assert "license" not in json.loads(replaced.output)["missing_recommended"]


def test_write_card_refuses_an_existing_output_unless_overwrite_and_always_a_folder(
    dataset_path: Path, tmp_path: Path
) -> None:
    output = tmp_path / "croissant.json"
    output.write_text("previous")
    with pytest.raises(OutputExistsError, match=r"croissant\.json already exists; pass --overwrite to replace it"):
        write_card(dataset_path, output)
    assert output.read_text() == "previous"
    write_card(dataset_path, output, overwrite=True)
    validated(output)
    with pytest.raises(OutputExistsError, match="is a folder; give a file name"):
        write_card(dataset_path, tmp_path, overwrite=True)
    folder = CliRunner().invoke(main, ["card", str(dataset_path), "-o", str(tmp_path), "--overwrite"])
    assert folder.exit_code == 2 and "is a folder; give a file name" in folder.output


@pytest.mark.parametrize("content", [b"not hdf5 at all", b""])
def test_a_file_that_is_not_a_dataset_is_bad_data(tmp_path: Path, content: bytes) -> None:
    source = tmp_path / "fake.h5"
    source.write_bytes(content)
    result = CliRunner().invoke(main, ["card", str(source), "-o", str(tmp_path / "card.json")])
    assert result.exit_code == 1 and "fake.h5" in result.output
    assert not (tmp_path / "card.json").exists()


def test_a_1_1_card_describes_the_truth_and_the_pixel_classes(dataset_path: Path, tmp_path: Path) -> None:
    from format.builders_1_1 import write_1_1

    path = tmp_path / "truth.h5"
    write_1_1(path)
    card = dataset_card(path)
    record_sets = {record_set["name"]: record_set for record_set in card["recordSet"]}
    assert "kinect0/pixel_class" in {field["name"] for field in record_sets["clouds"]["field"]}
    truth = {field["name"]: field for field in record_sets["truth"]["field"]}
    assert truth["vertices"]["source"]["extract"]["column"] == "/sessions/*/truth/vertices"
    assert "truth" not in {record_set["name"] for record_set in dataset_card(dataset_path)["recordSet"]}
    assert "softprop 1.1.0" in card["distribution"][0]["description"]
    write_card(path, tmp_path / "card.json", CardInfo(license=LICENSE, citation=CITATION, version="1.1.0"))
    validated(tmp_path / "card.json")
