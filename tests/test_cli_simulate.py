"""`softprop-data simulate` and `softprop-data demo` from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.format import validate

FAST = ["--image-size", "16", "--depth-size", "48x36"]


def test_simulate_writes_a_valid_dataset_and_reports_it_as_json(tmp_path: Path) -> None:
    output = tmp_path / "toy.h5"
    arguments = ["simulate", "--body", "toy", "--frames", "4", "--sessions", "2", "-o", str(output), "--json", *FAST]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["output"] == str(output)
    assert validate(output) == []


@pytest.mark.parametrize(
    "arguments",
    [
        ["--body", "octopus"],
        ["--body", "toy", "--format", "avi"],
        ["--body", "toy", "--frames", "0"],
        ["--body", "toy", "--sessions", "0"],
        ["--body", "toy", "--frames", "2", "--sessions", "3"],
        ["--body", "toy", "--image-size", "4"],
        ["--body", "toy", "--depth-size", "8x8"],
        ["--body", "toy", "--depth-size", "wide"],
    ],
)
def test_bad_simulate_arguments_are_usage_errors(tmp_path: Path, arguments: list[str]) -> None:
    result = CliRunner().invoke(main, ["simulate", *arguments, "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "x.h5").exists()


def test_an_existing_output_needs_overwrite(tmp_path: Path) -> None:
    output = tmp_path / "f.h5"
    output.write_text("keep me")
    arguments = ["simulate", "--body", "finger", "--frames", "2", "--sessions", "1", "-o", str(output), *FAST]
    refused = CliRunner().invoke(main, arguments)
    assert refused.exit_code == 2 and "--overwrite" in refused.output
    assert output.read_text() == "keep me"
    replaced = CliRunner().invoke(main, [*arguments, "--overwrite"])
    assert replaced.exit_code == 0, replaced.output
    assert validate(output) == []


def test_simulate_truth_stores_the_truth_inside_the_dataset_and_no_side_file(tmp_path: Path) -> None:
    from softprop_data.format import open_dataset

    output = tmp_path / "balloon.h5"
    arguments = ["simulate", "--body", "balloon", "--frames", "2", "--sessions", "1", "-o", str(output), "--truth"]
    result = CliRunner().invoke(main, [*arguments, *FAST])
    assert result.exit_code == 0, result.output
    assert [path.name for path in tmp_path.iterdir()] == ["balloon.h5"]
    assert validate(output) == []
    with open_dataset(output) as dataset:
        assert dataset.has_truth and dataset.truth(1) is not None
        cloud = dataset.view_cloud("kinect0", 1)
        assert cloud is not None and cloud.pixel_class is not None


@pytest.mark.slow
def test_the_quick_demo_runs_every_stage_and_resumes(tmp_path: Path) -> None:
    folder = tmp_path / "demo"
    first = CliRunner().invoke(main, ["demo", "-o", str(folder), "--quick"])
    assert first.exit_code == 0, first.output
    for expected in (
        "[1] simulate",
        "sync on",
        "valid:",
        "leakage",
        "[4] knn",
        "visible",
        "[6] submit",
        "[8] the final",
    ):
        assert expected in first.output
    assert "deepsoro's mean Hausdorff is" in first.output and "the paper: 77% lower" in first.output
    written = {path.relative_to(folder).as_posix() for path in folder.rglob("*")}
    expected = {"toy.h5", "balloon.h5", "balloon-rosbag2.h5", "toy-lcm.h5", "balloon-raw.h5", "toy-split-random.json"}
    expected |= {"toy-deepsoro.h5", "balloon-knn.h5", "scores/toy-deepsoro/results.json", "figures/toy-frame.png"}
    expected |= {"leaderboard/index.html", "leaderboard/README.md", "figures/bench.png"}
    assert expected <= written
    second = CliRunner().invoke(main, ["demo", "-o", str(folder), "--quick"])
    assert second.exit_code == 0, second.output
    assert second.output.count("already done") == 6


@pytest.mark.parametrize("fmt", ["raw", "rosbag1", "rosbag2", "mcap", "lcm"])
def test_every_export_format_carries_its_mapping_and_the_clock_truth(tmp_path: Path, fmt: str) -> None:
    import h5py

    from softprop_data.capture.mapping_reader import read_mapping

    output = tmp_path / fmt
    arguments = [
        "simulate",
        "--body",
        "balloon",
        "--frames",
        "6",
        "--sessions",
        "2",
        "--format",
        fmt,
        "-o",
        str(output),
    ]
    result = CliRunner().invoke(main, [*arguments, *FAST, "--views", "2"])
    assert result.exit_code == 0, result.output
    mapping = read_mapping(output / "mapping.toml")
    assert [session.id for session in mapping.sessions] == ["s01", "s02"]
    assert [view.name for view in mapping.views] == ["kinect0", "kinect1"]
    for session in mapping.sessions:
        assert (output / session.recording).exists()
    with h5py.File(output / "truth.h5") as truth:
        stamps, true = truth["s01/kinect0/stamp_ns"][()], truth["s01/kinect0/true_ns"][()]
        assert len(stamps) == len(true) > 0
        assert truth["s01/kinect0"].attrs["offset_ns"] == 12_500_000
