"""migrate(): the chain of steps that lifts old major versions to the current one."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from softprop_data.errors import MigrationError
from softprop_data.format import open_dataset, validate
from softprop_data.format.fingerprint import fingerprint_of_file
from softprop_data.format.hdf5 import attribute_list
from softprop_data.format.migrate import Migration, migrate, migration_chain, register_migration, unregister_migration


def metres_to_millimetres(source: Path, target: Path) -> None:
    """A test-only 0.x format: like 1.0 but clouds in metres."""
    shutil.copyfile(source, target)
    with h5py.File(target, "r+") as file:
        for session in attribute_list(file["sessions"].attrs["order"]):
            for view in file[f"sessions/{session}/clouds"]:
                points = file[f"sessions/{session}/clouds/{view}/points"]
                points[...] = points[()] * 1000.0
        file.attrs["schema_version"] = "1.0.0"
        file.attrs["fingerprint"] = fingerprint_of_file(
            file,
            attribute_list(file["cameras/internal"].attrs["order"]),
            attribute_list(file["cameras/external"].attrs["order"]),
            attribute_list(file["sessions"].attrs["order"]),
        )


@pytest.fixture
def zero_to_one() -> Iterator[Migration]:
    step = Migration(0, "1.0.0", metres_to_millimetres, "clouds from metres to millimetres")
    register_migration(step)
    yield step
    unregister_migration(0)


def make_version_zero(path: Path) -> np.ndarray:
    with h5py.File(path, "r+") as file:
        points = file["sessions/s01/clouds/kinect0/points"]
        original = points[()]
        points[...] = original / 1000.0
        file.attrs["schema_version"] = "0.9.0"
    return original


def test_an_old_major_version_runs_the_chain_and_validates(
    dataset_path: Path, tmp_path: Path, zero_to_one: Migration
) -> None:
    original = make_version_zero(dataset_path)
    output = tmp_path / "migrated.h5"

    result = migrate(dataset_path, output)

    assert (result.from_version, result.to_version) == ("0.9.0", "1.1.0")  # then on through the 1.0 -> 1.1 step
    assert result.steps[0] == "clouds from metres to millimetres" and result.steps[1].startswith("1.0 -> 1.1")
    assert validate(output) == []
    with open_dataset(output) as dataset:
        np.testing.assert_allclose(dataset.cloud("kinect0", 0), original[: len(dataset.cloud("kinect0", 0))], rtol=1e-6)
    assert sorted(item.name for item in tmp_path.iterdir() if item.name.startswith(".")) == []


def test_a_failing_step_leaves_nothing_at_the_destination(dataset_path: Path, tmp_path: Path) -> None:
    def broken(source: Path, target: Path) -> None:
        target.write_bytes(b"half")
        raise MigrationError("step failed")

    register_migration(Migration(0, "1.0.0", broken))
    try:
        make_version_zero(dataset_path)
        with pytest.raises(MigrationError, match="step failed"):
            migrate(dataset_path, tmp_path / "out.h5")
    finally:
        unregister_migration(0)
    assert not (tmp_path / "out.h5").exists()
    assert [item.name for item in tmp_path.iterdir() if item.name.startswith(".")] == []


def test_a_step_that_writes_an_invalid_file_is_caught(dataset_path: Path, tmp_path: Path) -> None:
    register_migration(Migration(0, "1.0.0", lambda source, target: shutil.copyfile(source, target)))
    try:
        make_version_zero(dataset_path)
        with pytest.raises(MigrationError, match="would not be valid"):
            migrate(dataset_path, tmp_path / "out.h5")
    finally:
        unregister_migration(0)
    assert not (tmp_path / "out.h5").exists()


def test_a_current_file_needs_no_migration(dataset_path: Path, tmp_path: Path) -> None:
    migrate(dataset_path, tmp_path / "current.h5")
    with pytest.raises(MigrationError, match="is current; nothing to migrate"):
        migrate(tmp_path / "current.h5", tmp_path / "out.h5")
    assert not (tmp_path / "out.h5").exists()


def test_a_gap_in_the_chain_says_to_convert_again() -> None:
    with pytest.raises(MigrationError, match="softprop-data convert"):
        migration_chain((0, 3, 0))


def test_steps_chain_across_several_majors() -> None:
    first = Migration(0, "1.0.0", lambda s, t: None)
    register_migration(first)
    try:
        assert migration_chain((0, 1, 0), (1, 0, 0)) == [first]
        assert migration_chain((1, 0, 0), (1, 0, 0)) == []
        assert [step.to_version for step in migration_chain((0, 1, 0))] == ["1.0.0", "1.1.0"]
        assert migration_chain((1, 1, 0)) == []
    finally:
        unregister_migration(0)
