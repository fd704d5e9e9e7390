"""The command line: one line and exit 1 for bad data, exit 2 for bad usage, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data import __version__
from softprop_data.cli import main


def run(*arguments: str) -> subprocess.CompletedProcess[str]:
    """Run the real console entry point in a fresh interpreter, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "softprop_data.cli", *arguments], capture_output=True, text=True, timeout=120
    )


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def _not_hdf5(path: Path) -> None:
    path.write_bytes(b"PK\x03\x04 this is a zip, not HDF5")


def _edit(change: Callable[[h5py.File], None]) -> Callable[[Path], None]:
    def apply(path: Path) -> None:
        with h5py.File(path, "r+") as file:
            change(file)

    return apply


def _offsets_past_end(file: h5py.File) -> None:
    offsets = file["sessions/s01/clouds/kinect0/offsets"]
    offsets[-1] = offsets[-1] + 100


BAD_FILES = {
    "truncated": _truncate,
    "not-hdf5": _not_hdf5,
    "missing-dataset": _edit(lambda file: file.__delitem__("sessions/s02/time_ns")),
    "offsets-past-p": _edit(_offsets_past_end),
    "nan-points": _edit(lambda file: file["sessions/s01/clouds/kinect0/points"].__setitem__(0, [np.nan] * 3)),
    "newer-version": _edit(lambda file: file.attrs.__setitem__("schema_version", "2.0.0")),
    "complete-unset": _edit(lambda file: file.attrs.__setitem__("complete", False)),
}


@pytest.mark.parametrize("damage", sorted(BAD_FILES))
def test_validate_prints_each_problem_on_a_line_naming_the_file_and_exits_1(dataset_path: Path, damage: str) -> None:
    BAD_FILES[damage](dataset_path)
    result = run("validate", str(dataset_path))
    assert result.returncode == 1
    assert "Traceback" not in result.stdout + result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines and all(line.startswith(f"{dataset_path}: ") for line in lines)


@pytest.mark.parametrize("damage", sorted(BAD_FILES))
def test_info_on_bad_data_prints_one_line_naming_the_file_and_exits_1(dataset_path: Path, damage: str) -> None:
    BAD_FILES[damage](dataset_path)
    result = CliRunner().invoke(main, ["info", str(dataset_path)])
    assert result.exit_code == 1
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(dataset_path) in lines[0] and lines[0].startswith("error: ")


def test_validate_says_valid_and_exits_0(dataset_path: Path) -> None:
    result = run("validate", str(dataset_path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "valid" in result.stdout


def test_validate_json_lists_problems(dataset_path: Path) -> None:
    BAD_FILES["nan-points"](dataset_path)
    result = CliRunner().invoke(main, ["validate", "--json", str(dataset_path)])
    assert result.exit_code == 1
    report = json.loads(result.output)
    assert report["valid"] is False
    assert report["problems"][0]["location"] == "/sessions/s01/clouds/kinect0/points"


def test_info_shows_sessions_cameras_views_totals_and_fingerprint(dataset_path: Path) -> None:
    result = CliRunner().invoke(main, ["info", str(dataset_path)])
    assert result.exit_code == 0, result.output
    for expected in ("softprop 1.0.0", "s01", "s02", "cam0", "kinect1", "compliant", "7 frames", "/sessions"):
        assert expected in result.output
    with h5py.File(dataset_path) as file:
        assert file.attrs["fingerprint"] in result.output


def test_info_json_has_counts_and_sizes_per_group(dataset_path: Path) -> None:
    result = CliRunner().invoke(main, ["info", "--json", str(dataset_path)])
    summary = json.loads(result.output)
    assert summary["frames"] == 7
    assert [session["frames"] for session in summary["sessions"]] == [4, 3]
    assert [session["deformation"] for session in summary["sessions"]] == ["free", "compliant"]
    assert [view["frames_present"] for view in summary["views"]] == [7, 3]
    assert set(summary["stored_bytes_by_group"]) == {"/body", "/cameras", "/normalization", "/sessions"}
    assert summary["stored_bytes_by_group"]["/sessions"] > 0


def test_version_comes_from_the_package_metadata() -> None:
    result = run("--version")
    assert result.returncode == 0
    assert __version__ in result.stdout and __version__ != "0.0.0+unknown"


@pytest.mark.parametrize("command", [[], ["validate"], ["info"], ["migrate"]])
def test_every_command_has_help(command: list[str]) -> None:
    result = CliRunner().invoke(main, [*command, "--help"])
    assert result.exit_code == 0
    assert "Usage:" in result.output


def test_bad_usage_exits_2() -> None:
    assert CliRunner().invoke(main, ["validate"]).exit_code == 2
    assert CliRunner().invoke(main, ["no-such-command"]).exit_code == 2
    assert CliRunner().invoke(main, ["migrate", "x.h5"]).exit_code == 2


def test_a_missing_file_is_bad_data(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["info", str(tmp_path / "absent.h5")])
    assert result.exit_code == 1
    assert "no such file" in result.output


def test_migrate_on_a_current_file_says_there_is_nothing_to_do(dataset_path: Path, tmp_path: Path) -> None:
    current = tmp_path / "current.h5"
    assert CliRunner().invoke(main, ["migrate", str(dataset_path), "-o", str(current)]).exit_code == 0  # 1.0 -> 1.1
    result = CliRunner().invoke(main, ["migrate", str(current), "-o", str(tmp_path / "new.h5")])
    assert result.exit_code == 1
    assert "nothing to migrate" in result.output
    assert not (tmp_path / "new.h5").exists()


WITHOUT_TORCH = """
import json, sys
sys.modules["torch"] = None  # what an install without the [models] extra looks like to an import
from click.testing import CliRunner
from softprop_data.cli import main
folder = sys.argv[1]
calls = {
    "train": ["train", f"{folder}/d.h5", "--split", f"{folder}/s.json", "-o", f"{folder}/run"],
    "predict": ["predict", folder, f"{folder}/d.h5", "--split", f"{folder}/s.json", "-o", f"{folder}/p.h5"],
    "bench": ["bench", folder],
    "ablate": ["ablate", f"{folder}/d.h5", "--split", f"{folder}/s.json", "-o", f"{folder}/ablate"],
}
results = {}
for name, arguments in calls.items():
    result = CliRunner().invoke(main, arguments)
    results[name] = [result.exit_code, result.output, repr(result.exception)]
print(json.dumps(results))
"""


def test_model_commands_without_torch_say_to_install_the_models_extra_in_one_line(tmp_path: Path) -> None:
    for name in ("d.h5", "s.json"):
        (tmp_path / name).write_bytes(b"")
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_TORCH, str(tmp_path)], capture_output=True, text=True, check=True
    )
    for command, (code, output, exception) in json.loads(done.stdout).items():
        assert code == 2, (command, output, exception)
        assert output.strip().splitlines() == [
            f"error: softprop-data {command} needs torch, which is not installed here; install it with "
            "pip install 'softprop-data[models]' (make test and make demo do)"
        ]
    assert not (tmp_path / "run").exists() and not (tmp_path / "ablate").exists()
