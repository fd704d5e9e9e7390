"""Outputs: never one of the command's inputs, refused in one line where they cannot be made, strict JSON.

Every refusal goes through ``refused`` (exit code, one line naming the path, inputs byte-identical);
every success checks that what was written is valid (strict JSON, a Croissant card mlcroissant accepts).
"""

from __future__ import annotations

import errno
import json
import math
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from builders import header, make_frames
from reliability.refusal import refused, run_cli

from softprop_data._atomic import atomic_destination, check_output_folder, refuse_same_file, replace_into
from softprop_data.errors import OutputError, SameFileError, SoftPropError
from softprop_data.format import DatasetWriter, SessionInfo, open_dataset
from softprop_data.scoring import SubmissionInfo, SubmissionWriter
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, manifest_sha256, write_manifest


def strict_json(text: str) -> Any:
    """Parse ``text`` refusing NaN and Infinity, as any strict JSON parser does."""

    def refuse(constant: str) -> Any:
        raise AssertionError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def scored(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small simulated dataset, its session split and the ground truth as a submission (runtime NaN)."""
    root = tmp_path_factory.mktemp("outputs")
    dataset = simulate(
        SimulationConfig("balloon", frames=12, sessions=3, seed=1, image_size=(16, 16), depth_size=(64, 48)),
        root / "b.h5",
    )
    split = root / "split.json"
    write_manifest(make_split(dataset, "session", leakage=False), split)
    submission = root / "truth.h5"
    with open_dataset(dataset) as data:
        info = SubmissionInfo("ground-truth", data.fingerprint, manifest_sha256(split), runtime_ms_per_frame=math.nan)
        with SubmissionWriter(submission, info, ["kinect0"]) as writer:
            for uid in json.loads(split.read_text())["parts"]["test"]["frame_uids"]:
                cloud = data.cloud("kinect0", data.index_of(uid))
                assert cloud is not None
                writer.add(uid, {"kinect0": cloud})
    return {"root": root, "dataset": dataset, "split": split, "submission": submission}


def score_args(scored: dict[str, Path], output: Path) -> list[str | Path]:
    return ["score", scored["dataset"], "--split", scored["split"], "--submission", scored["submission"], "-o", output]


# -- an output that is one of the inputs ---------------------------------------------------------------------


def test_refuse_same_file_sees_links_hard_links_dot_dots_and_inputs_inside_an_output_folder(tmp_path: Path) -> None:
    data = tmp_path / "data.h5"
    data.write_bytes(b"x")
    (tmp_path / "link.h5").symlink_to(data)
    os.link(data, tmp_path / "hard.h5")
    for output in (data, tmp_path / "link.h5", tmp_path / "hard.h5", tmp_path / "new" / ".." / "data.h5", tmp_path):
        with pytest.raises(SameFileError, match="is also an input of this command"):
            refuse_same_file(output, [None, data])
    refuse_same_file(tmp_path, [data], inside=False)  # a file output: a folder is the writer's own refusal
    refuse_same_file(tmp_path / "other.h5", [data, None])


@pytest.mark.parametrize(
    "command",
    [
        ["card", "{data}", "-o", "{data}", "--overwrite"],
        ["split", "{data}", "-o", "{data}", "--overwrite"],
        ["split", "{data}", "-o", "{link}", "--overwrite"],
        ["card", "{data}", "-o", "{hard}", "--overwrite"],
        ["migrate", "{data}", "-o", "{link}"],
    ],
    ids=["card-onto-its-dataset", "split-onto-its-dataset", "split-onto-a-link", "card-onto-a-hard-link", "migrate"],
)
def test_a_command_never_replaces_its_own_dataset(dataset_path: Path, tmp_path: Path, command: list[str]) -> None:
    (tmp_path / "link.h5").symlink_to(dataset_path)
    os.link(dataset_path, tmp_path / "hard.h5")
    names = {"data": str(dataset_path), "link": str(tmp_path / "link.h5"), "hard": str(tmp_path / "hard.h5")}
    args = [part.format(**names) for part in command]
    line = refused(
        args, exit_code=2, names=[args[args.index("-o") + 1], "write the output elsewhere"], inputs=[tmp_path]
    )
    assert "also an input" in line


def test_baseline_never_replaces_its_split(scored: dict[str, Path]) -> None:
    split = scored["split"]
    args = ["baseline", "rest", scored["dataset"], "--split", split, "-o", split, "--overwrite"]
    refused(args, exit_code=2, names=[split], inputs=[scored["dataset"], split])


def test_show_never_draws_over_its_dataset_through_a_link(dataset_path: Path, tmp_path: Path) -> None:
    figure = tmp_path / "figure.png"
    figure.symlink_to(dataset_path)
    args = ["show", dataset_path, "--frame", "s01/000000", "-o", figure, "--overwrite"]
    refused(args, exit_code=2, names=[figure, dataset_path], inputs=[dataset_path])


def test_score_never_writes_into_the_folder_that_holds_its_inputs(scored: dict[str, Path]) -> None:
    refused(score_args(scored, scored["root"]), exit_code=2, names=[scored["root"]], inputs=[scored["root"]])


# -- an output that cannot be made where it was asked for ----------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["card", "{data}", "-o", "{blocker}/card.json"],
        ["split", "{data}", "-o", "{blocker}/sub/split.json"],
        ["show", "{data}", "--frame", "s01/000000", "-o", "{blocker}/figure.png"],
        ["simulate", "--body", "toy", "--frames", "2", "--sessions", "1", "-o", "{blocker}/sim.h5"],
    ],
    ids=["card", "split", "show", "simulate"],
)
def test_an_output_under_a_file_is_one_line_naming_that_file(
    dataset_path: Path, tmp_path: Path, command: list[str]
) -> None:
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file, not a folder\n")
    args = [part.format(data=dataset_path, blocker=blocker) for part in command]
    line = refused(args, exit_code=1, names=[blocker, "is a file, not a folder"], inputs=[dataset_path, blocker])
    assert "write the output elsewhere" in line


def test_score_and_baseline_outputs_under_a_file_are_refused_before_any_work(scored: dict[str, Path]) -> None:
    blocker = scored["root"] / "blocker.txt"
    blocker.write_text("x")
    inputs = [scored["dataset"], scored["split"], scored["submission"], blocker]
    refused(score_args(scored, blocker / "scores"), exit_code=1, names=[blocker], inputs=inputs)
    baseline = ["baseline", "rest", scored["dataset"], "--split", scored["split"], "-o", blocker / "rest.h5"]
    refused(baseline, exit_code=1, names=[blocker], inputs=inputs)


def test_an_output_in_a_read_only_folder_is_one_line_for_root_too(dataset_path: Path, tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        args = ["card", dataset_path, "-o", locked / "card.json"]
        refused(args, exit_code=1, names=[locked, "not writable"], inputs=[dataset_path])
    finally:
        locked.chmod(0o755)


def test_a_folder_the_process_may_not_write_is_refused_before_any_work(
    dataset_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != locked and real_access(path, mode))
    args = ["split", dataset_path, "-o", locked / "deeper" / "split.json"]
    refused(args, exit_code=1, names=[locked, "not writable"], inputs=[dataset_path])
    assert not any(locked.iterdir())


def test_an_os_error_about_the_output_is_one_output_error_and_no_partial_file(tmp_path: Path) -> None:
    destination = tmp_path / "out.json"
    with pytest.raises(OutputError, match=rf"{destination}: cannot write it \(Permission denied\)"):  # noqa: SIM117
        with atomic_destination(destination) as temporary:
            raise PermissionError(errno.EACCES, "Permission denied", str(temporary))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FileNotFoundError):  # noqa: SIM117 (an input's error is not dressed up as an output's)
        with atomic_destination(destination):
            raise FileNotFoundError(errno.ENOENT, "No such file", str(tmp_path / "input.h5"))
    check_output_folder(tmp_path / "new" / "deeper" / "x.json")  # missing folders are made, not refused


def test_a_folder_another_run_filled_first_is_one_line_and_the_temporary_is_gone(tmp_path: Path) -> None:
    destination, temporary = tmp_path / "scores", tmp_path / ".scores.partial"
    (destination / "results.json").parent.mkdir()
    (destination / "results.json").write_text("{}")
    temporary.mkdir()
    with pytest.raises(OutputError, match="another run wrote it meanwhile"):
        replace_into(temporary, destination)
    assert (destination / "results.json").read_text() == "{}"


def test_concurrent_scores_into_one_folder_each_succeed_or_refuse_in_one_line(scored: dict[str, Path]) -> None:
    output = scored["root"] / "concurrent"
    outcomes: list[str] = []
    start = threading.Barrier(3)

    def one_run() -> None:
        start.wait()
        try:
            score_submission(scored["dataset"], scored["split"], scored["submission"], output, workers=1)
            outcomes.append("scored")
        except SoftPropError as error:
            assert "\n" not in str(error) and str(output) in str(error)
            outcomes.append("refused")

    threads = [threading.Thread(target=one_run) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(outcomes) == ["refused", "refused", "scored"], outcomes
    assert sorted(path.name for path in output.iterdir()) == [
        "hausdorff_by_session.png",
        "hausdorff_histogram.png",
        "per_frame.csv",
        "results.json",
    ]
    assert not [path for path in scored["root"].iterdir() if path.name.endswith(".partial")]
    strict_json((output / "results.json").read_text())


# -- click's own usage errors, and option values that are bad usage ------------------------------------------


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["validate"], ["Missing argument 'FILE'", "softprop-data validate --help"]),
        (["no-such-command"], ["No such command", "softprop-data --help"]),
        (["split", "{data}", "-o", "{out}", "--ratio", "nan:1"], ["--ratio", "nan:1"]),
        (["split", "{data}", "-o", "{out}", "--ratio", "0:1"], ["--ratio", "0:1"]),
        (["split", "{data}", "-o", "{out}", "--val-ratio", "nan"], ["--val-ratio", "nan"]),
        (["split", "{data}", "-o", "{out}", "--val-ratio", "abc"], ["--val-ratio", "softprop-data split --help"]),
        (["train", "--device", "bogus", "{data}"], ["--device", "bogus", "softprop-data train --help"]),
        (["predict", "--device", "cuda:x", "{data}"], ["--device", "cuda:x"]),
        (["bench", "--device", "gpu", "{folder}"], ["--device", "gpu"]),
    ],
    ids=[
        "missing-argument",
        "no-such-command",
        "ratio-nan",
        "ratio-zero",
        "val-nan",
        "val-text",
        "train",
        "predict",
        "bench",
    ],
)
def test_bad_usage_is_one_line_exit_2(dataset_path: Path, tmp_path: Path, args: list[str], names: list[str]) -> None:
    given = [part.format(data=dataset_path, out=tmp_path / "split.json", folder=tmp_path) for part in args]
    refused(given, exit_code=2, names=names, inputs=[dataset_path])
    assert not (tmp_path / "split.json").exists()


@pytest.mark.parametrize(
    ("option", "value"),
    [("--version", "x"), ("--date-published", "yesterday"), ("--license", '";'), ("--url", "javascript:alert(1)")],
)
def test_card_options_a_croissant_card_cannot_hold_are_bad_usage(
    dataset_path: Path, tmp_path: Path, option: str, value: str
) -> None:
    card = tmp_path / "card.json"
    refused(
        ["card", dataset_path, "-o", card, option, value], exit_code=2, names=[option, value], inputs=[dataset_path]
    )
    assert not card.exists()


def test_a_card_from_a_file_whose_metadata_it_cannot_hold_is_bad_data(tmp_path: Path) -> None:
    data = tmp_path / "odd-metadata.h5"
    with DatasetWriter(data, **header()) as writer:  # type: ignore[arg-type]
        info = SessionInfo("s01", "free", operator="op", date="2026-01-02", metadata={"version": "v2 final"})
        writer.write_session(info, make_frames(0, 3, with_pose=True))
    card = tmp_path / "card.json"
    refused(["card", data, "-o", card], exit_code=1, names=[data, "'v2 final'", "--version"], inputs=[data])
    assert run_cli(["card", data, "-o", card, "--version", "2.0.0"]).exit_code == 0


@pytest.mark.filterwarnings("ignore:ConjunctiveGraph is deprecated:DeprecationWarning")
def test_a_card_with_every_option_given_passes_mlcroissant(dataset_path: Path, tmp_path: Path) -> None:
    import mlcroissant

    card = tmp_path / "card.json"
    options = ["--license", "CC-BY-4.0", "--version", "1.2.0", "--date-published", "2026-01-31"]
    options += ["--citation", "@misc{softprop}", "--url", "https://example.org/softprop"]
    result = run_cli(["card", dataset_path, "-o", card, *options])
    assert result.exit_code == 0, result.output
    document = strict_json(card.read_text())
    assert document["version"] == "1.2.0" and document["license"] == "CC-BY-4.0"
    dataset = mlcroissant.Dataset(jsonld=card)
    assert not dataset.metadata.ctx.issues.errors and not dataset.metadata.ctx.issues.warnings
    assert dataset.metadata.version == "1.2.0" and dataset.metadata.date_published.year == 2026
    assert [record["sessions/id"] for record in dataset.records("sessions")]


# -- strict JSON out -----------------------------------------------------------------------------------------


def test_results_json_and_score_json_with_a_nan_runtime_are_strict_json(scored: dict[str, Path]) -> None:
    output = scored["root"] / "nan-runtime"
    result = run_cli([*score_args(scored, output), "--json"])
    assert result.exit_code == 0, result.stderr
    written = strict_json((output / "results.json").read_text())
    printed = strict_json(result.stdout)
    assert written["runtime_ms_per_frame"] is None and printed["runtime_ms_per_frame"] is None
    assert np.isfinite(written["hausdorff_mm"]["mean"]) and printed["hausdorff_mm"] == written["hausdorff_mm"]
