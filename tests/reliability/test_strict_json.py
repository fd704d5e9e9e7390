"""Strict JSON in stored attributes: a session's ``metadata`` holding NaN, an infinity or 1e999 is not JSON.

Python's ``json`` reads ``NaN`` and ``Infinity`` (and turns 1e999 into an infinity), no other JSON parser does:
``validate`` refuses such a file naming the HDF5 path and attribute, every command that reads the sessions
refuses it in one line, and neither the dataset writer nor the mapping writer ever writes one.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from builders import SESSIONS, header, make_frames, write_dataset
from reliability.refusal import refused, run_cli

from softprop_data.capture.mapping_reader import read_mapping
from softprop_data.capture.mapping_writer import mapping_text
from softprop_data.errors import RecordError, SchemaError
from softprop_data.format import DatasetWriter, validate
from softprop_data.simulate import SimulationConfig, simulate

ATTRIBUTE = "/sessions/s01/@metadata"
NOT_STRICT = {
    "NaN and Infinity": ('{"x": NaN, "y": Infinity}', "NaN"),
    "-Infinity": ('{"hands": [1, -Infinity]}', "-Infinity"),
    "a number beyond float64": ('{"z": 1e999}', "1e999"),
}
"""metadata text -> what the refusal names."""

READERS = {
    "info": lambda data, out: ["info", data],
    "card": lambda data, out: ["card", data, "-o", out / "card.json"],
    "split": lambda data, out: ["split", data, "--method", "session", "--test-sessions", "s02", "-o", out / "s.json"],
}
"""Commands that read the sessions' metadata: each must refuse the file (exit 1) and write nothing."""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("strict") / "data.h5"
    write_dataset(path)
    return path


def with_metadata(dataset: Path, tmp_path: Path, text: str) -> Path:
    """A copy of ``dataset`` whose first session's metadata attribute is ``text``."""
    path = Path(shutil.copy(dataset, tmp_path / "data.h5"))
    with h5py.File(path, "r+") as file:
        file["sessions/s01"].attrs["metadata"] = text
    return path


@pytest.mark.parametrize(("text", "named"), NOT_STRICT.values(), ids=NOT_STRICT.keys())
def test_validate_refuses_session_metadata_that_is_not_strict_json_naming_the_path_and_attribute(
    dataset: Path, tmp_path: Path, text: str, named: str
) -> None:
    path = with_metadata(dataset, tmp_path, text)
    problems = [str(problem) for problem in validate(path)]
    assert len(problems) == 1 and problems[0].startswith(f"{path}: {ATTRIBUTE}: holds {named}"), problems
    result = run_cli(["validate", path])
    assert result.exit_code == 1 and f"{path}: {ATTRIBUTE}: holds {named}" in result.output


def test_validate_still_accepts_metadata_of_finite_numbers_and_nulls(dataset: Path, tmp_path: Path) -> None:
    path = with_metadata(dataset, tmp_path, '{"x": 1.5e300, "y": null, "z": [-0.0, 2]}')
    assert validate(path) == []


@pytest.mark.parametrize("command", READERS, ids=READERS.keys())
@pytest.mark.parametrize(("text", "named"), NOT_STRICT.values(), ids=NOT_STRICT.keys())
def test_every_command_reading_sessions_refuses_metadata_that_is_not_strict_json_in_one_line(
    dataset: Path, tmp_path: Path, command: str, text: str, named: str
) -> None:
    path = with_metadata(dataset, tmp_path, text)
    outputs = tmp_path / "out"
    outputs.mkdir()
    refused(READERS[command](path, outputs), exit_code=1, names=[path, ATTRIBUTE, named], inputs=[path])
    assert not list(outputs.iterdir())


@pytest.mark.parametrize(
    ("value", "when"),
    [(float("nan"), "start"), (float("inf"), "start"), ([1.0, -float("inf")], "start"), (np.nan, "end")],
    ids=["NaN", "Infinity", "-Infinity in a list", "NaN in the report set after the frames"],
)
def test_the_dataset_writer_never_stores_metadata_that_is_not_strict_json(
    tmp_path: Path, value: object, when: str
) -> None:
    destination = tmp_path / "data.h5"
    info = SESSIONS[0] if when == "end" else dataclasses.replace(SESSIONS[0], metadata={"x": value})
    refusal = r"session 's01' metadata \(/sessions/s01/@metadata\) holds NaN or an inf"
    with (
        pytest.raises(RecordError, match=refusal),
        DatasetWriter(destination, **header()) as writer,
        writer.session(info) as session,
    ):
        for frame in make_frames(0, 2, with_pose=False):
            session.append(frame)
        session.set_metadata({"report": value})
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def raw_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = SimulationConfig(
        "balloon", frames=3, sessions=1, seed=3, views=1, image_size=(16, 16), depth_size=(40, 30)
    )
    return simulate(config, tmp_path_factory.mktemp("strict-raw") / "raw", "raw")


@pytest.mark.parametrize("key", ["metadata", "capture_metadata", "rig_metadata"])
def test_convert_refuses_mapping_metadata_that_is_not_strict_json_naming_the_key(
    raw_export: Path, tmp_path: Path, key: str
) -> None:
    folder = Path(shutil.copytree(raw_export, tmp_path / "raw"))
    mapping = folder / "mapping.toml"
    lines = mapping.read_text().splitlines()
    line = next(index for index, text in enumerate(lines) if text.startswith(f'{key} = "{{'))
    lines[line] = lines[line].replace('"{', '"{\\"x\\": NaN, ', 1)
    mapping.write_text("\n".join(lines) + "\n")
    args = ["convert", folder, "-o", tmp_path / "out.h5"]
    refused(args, exit_code=1, names=[mapping, key, "holds NaN"], inputs=[folder])
    assert not (tmp_path / "out.h5").exists()


def test_the_mapping_writer_never_writes_metadata_that_is_not_strict_json(raw_export: Path) -> None:
    mapping = read_mapping(raw_export / "mapping.toml")
    session = dataclasses.replace(mapping.sessions[0], metadata={"x": float("inf")})
    broken = dataclasses.replace(mapping, sessions=(session, *mapping.sessions[1:]))
    with pytest.raises(SchemaError, match=r"new\.toml: key 'sessions\.s01\.metadata' holds NaN or an infinity"):
        mapping_text(broken, "new.toml")
