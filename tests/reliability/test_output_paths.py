"""Where outputs go: below a file, in or onto a read-only folder, through ``..``, after a failure (every writer).

Every command that writes names its outputs through one option type (``commands.checked.output_path``),
so one table, ``WRITERS``, covers them all. The inputs in the table are not data at all (a text file for
the dataset, the split and the submission; an empty folder for a recording or a run): a refusal that names
the output therefore proves that the output was checked before any input was read. Every refusal goes
through ``refused`` (exit code, one line naming the path, inputs byte-identical).
"""

from __future__ import annotations

import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
from reliability.refusal import refused, run_cli

from softprop_data.cli import main

SUBMIT = ["leaderboard", "submit", "{data}", "--split", "{split}", "--submission", "{data}", "--method", "m"]
WRITERS: dict[str, tuple[list[str], str]] = {
    "simulate": (["simulate", "--body", "toy", "--frames", "2", "--sessions", "3", "-o", "{out}"], "sim.h5"),
    "simulate-export": (["simulate", "--body", "toy", "--format", "raw", "--frames", "2", "-o", "{out}"], "export"),
    "convert": (["convert", "{folder}", "-o", "{out}"], "converted.h5"),
    "register": (["register", "{folder}", "-o", "{out}"], "mapping.toml"),
    "migrate": (["migrate", "{data}", "-o", "{out}"], "migrated.h5"),
    "card": (["card", "{data}", "-o", "{out}"], "card.json"),
    "show": (["show", "{data}", "--frame", "s01/000000", "-o", "{out}"], "figure.png"),
    "split": (["split", "{data}", "-o", "{out}"], "split.json"),
    "score": (["score", "{data}", "--split", "{split}", "--submission", "{data}", "-o", "{out}"], "scores"),
    "baseline": (["baseline", "rest", "{data}", "--split", "{split}", "-o", "{out}"], "rest.h5"),
    "export-public": (
        ["export-public", "{data}", "--split", "{split}", "-o", "{out}", "--labels-out", "{elsewhere}/l.h5"],
        "public.h5",
    ),
    "export-public-labels": (
        ["export-public", "{data}", "--split", "{split}", "--labels-out", "{out}", "-o", "{elsewhere}/p.h5"],
        "labels.h5",
    ),
    "train": (["train", "{data}", "--split", "{split}", "-o", "{out}"], "run"),
    "predict": (["predict", "{folder}", "{data}", "--split", "{split}", "-o", "{out}"], "predicted.h5"),
    "ablate": (["ablate", "{data}", "--split", "{split}", "-o", "{out}"], "ablation"),
    "leaderboard-submit": (
        [*SUBMIT, "--store", "{out}"],
        "lb.sqlite",
    ),
    "leaderboard-render": (["leaderboard", "render", "--store", "{folder}/none.sqlite", "-o", "{out}"], "site"),
    "leaderboard-import": (["leaderboard", "import", "{folder}", "--store", "{out}"], "lb.sqlite"),
    "demo": (["demo", "--quick", "-o", "{out}"], "demo"),
}
"""Every writing command (and each of its outputs): its arguments, and the name its output takes."""
FOLDER_OUTPUTS = ("simulate-export", "score", "train", "ablate", "leaderboard-render", "demo")
"""The writers whose output is a folder they fill or replace."""
NO_QUICK_FAILURE = {"demo"}
"""Writers that take no input to fail on: a run with a good output would do the whole work."""


@pytest.fixture(autouse=True)
def _plotting_imported() -> Iterator[None]:
    """Wait for the matplotlib import that ``score`` starts on a thread, which a refused score leaves running:
    the next test's own import of matplotlib would race it (a partially initialised module)."""
    yield
    for thread in threading.enumerate():
        if thread.name == "softprop-import-matplotlib":
            thread.join()


@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, Path]:
    """Inputs that exist but are no data: a text file (dataset, split, submission) and an empty folder."""
    (tmp_path / "in").mkdir()
    data = tmp_path / "in" / "not-data.h5"
    data.write_text("not a dataset, not a split\n")
    folder = tmp_path / "in" / "empty"
    folder.mkdir()
    (tmp_path / "elsewhere").mkdir()
    return {"data": data, "split": data, "folder": folder, "elsewhere": tmp_path / "elsewhere"}


def _args(writer: str, inputs: dict[str, Path], output: Path | str) -> list[str]:
    return [part.format(**inputs, out=output) for part in WRITERS[writer][0]]


def _tree(root: Path) -> set[Path]:
    return {root, *root.rglob("*")}


def _output_name(writer: str) -> str:
    return WRITERS[writer][1]


# -- one option type for every output ------------------------------------------------------------------------


def _leaf_commands(command: click.Command, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], click.Command]]:
    if isinstance(command, click.Group):
        return [found for name, sub in command.commands.items() for found in _leaf_commands(sub, (*path, name))]
    return [(path, command)]


def _output_parameters() -> set[tuple[str, str]]:
    from softprop_data.commands.checked import output_path

    kind = type(output_path())
    return {
        (" ".join(path), param.name or "")
        for path, command in _leaf_commands(main)
        for param in command.params
        if isinstance(param.type, kind)
    }


def test_every_option_that_names_an_output_is_checked_by_the_one_output_type() -> None:
    named_outputs = {
        (" ".join(path), param.name or "")
        for path, command in _leaf_commands(main)
        for param in command.params
        if "-o" in param.opts or param.name == "labels_out"
    }
    written_stores = {("leaderboard submit", "store"), ("leaderboard import", "store")}
    assert named_outputs | written_stores == _output_parameters()
    assert {command for command, _ in _output_parameters()} == {
        " ".join(args[: 2 if args[0] == "leaderboard" else 1]) for args, _ in WRITERS.values()
    }, "WRITERS must hold every writing command"


# -- an output below a file ----------------------------------------------------------------------------------


@pytest.mark.parametrize("writer", WRITERS)
def test_every_writer_refuses_an_output_below_a_file_in_one_line_before_reading_its_inputs(
    writer: str, inputs: dict[str, Path], tmp_path: Path
) -> None:
    blocker = tmp_path / "mapping.toml"
    blocker.write_text("a file, not a folder\n")
    before = _tree(tmp_path)
    args = _args(writer, inputs, blocker / "sub" / _output_name(writer))
    line = refused(args, exit_code=1, names=[blocker, "is a file, not a folder"], inputs=[tmp_path])
    assert "write the output elsewhere" in line
    assert _tree(tmp_path) == before, "the refusal made something"


def test_register_below_a_file_is_one_line_from_the_library_too(tmp_path: Path) -> None:
    from softprop_data.converters.register import register_extrinsics
    from softprop_data.errors import OutputError

    source = tmp_path / "tgt"
    source.mkdir()
    (source / "mapping.toml").write_text("[not]\n")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        register_extrinsics(source, source / "mapping.toml" / "x.toml")


# -- a read-only folder is the user's ------------------------------------------------------------------------


@pytest.fixture
def locked(tmp_path: Path) -> Iterator[Path]:
    """An empty folder of mode 0555 (refused by its mode bits, so for root too)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    yield folder
    folder.chmod(0o755)


@pytest.mark.parametrize("writer", WRITERS)
def test_every_writer_refuses_an_output_in_a_folder_without_write_bits_and_leaves_it_as_it_was(
    writer: str, inputs: dict[str, Path], locked: Path
) -> None:
    args = _args(writer, inputs, locked / _output_name(writer))
    refused(args, exit_code=1, names=[locked, "not writable"], inputs=[inputs["data"]])
    assert stat.S_IMODE(locked.stat().st_mode) == 0o555 and not any(locked.iterdir())


@pytest.mark.parametrize("writer", FOLDER_OUTPUTS)
def test_a_folder_output_without_write_bits_is_refused_naming_it_and_kept_with_its_mode(
    writer: str, inputs: dict[str, Path], locked: Path
) -> None:
    args = [*_args(writer, inputs, locked), *(["--overwrite"] if writer == "simulate-export" else [])]
    line = refused(args, exit_code=1, names=[locked, "read-only folder", "0555"], inputs=[inputs["data"]])
    assert "left as it is" in line
    assert stat.S_IMODE(locked.stat().st_mode) == 0o555 and not any(locked.iterdir())


def test_score_onto_an_empty_read_only_folder_neither_replaces_nor_fills_it(locked: Path) -> None:
    from softprop_data.errors import OutputError
    from softprop_data.scoring.output import check_output

    with pytest.raises(OutputError, match=r"read-only folder \(mode 0555\)"):
        check_output(locked, [])
    assert locked.is_dir() and stat.S_IMODE(locked.stat().st_mode) == 0o555


# -- no stray folders ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("writer", sorted(set(WRITERS) - NO_QUICK_FAILURE))
def test_a_failed_writer_leaves_no_folder_for_its_output_nor_one_named_before_a_dot_dot(
    writer: str, inputs: dict[str, Path], tmp_path: Path
) -> None:
    for output in (tmp_path / "new" / "deeper" / _output_name(writer), tmp_path / "odd" / ".." / "x" / "y"):
        result = run_cli(_args(writer, inputs, output))
        assert result.exit_code in (1, 2), (result.exit_code, result.output)
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr  # ablate says what it trains
    assert not {"new", "odd", "x"} & {path.name for path in tmp_path.iterdir()}


@pytest.mark.parametrize(
    ("command", "name"),
    [
        (["show", "{data}", "--frame", "s01/000000", "-o", "{out}"], "figure.png"),
        (["card", "{data}", "-o", "{out}"], "card.json"),
        (["split", "{data}", "-o", "{out}"], "split.json"),
        (["simulate", "--body", "finger", "--frames", "2", "--sessions", "1", "--image-size", "16"], "sim.h5"),
        (["simulate", "--body", "finger", "--frames", "2", "--sessions", "1", "--format", "raw"], "export"),
    ],
    ids=["show", "card", "split", "simulate", "simulate-export"],
)
def test_an_output_through_a_dot_dot_is_written_where_it_resolves_and_makes_no_folder_on_the_way(
    dataset_path: Path, tmp_path: Path, command: list[str], name: str
) -> None:
    output = tmp_path / "new" / ".." / name
    args = [part.format(data=dataset_path, out=output) for part in command]
    args += [] if "-o" in command else ["--depth-size", "48x36", "-o", str(output)]
    result = run_cli(args)
    assert result.exit_code == 0, result.output
    assert (tmp_path / name).exists() and not (tmp_path / "new").exists()


def test_an_interrupted_simulation_removes_the_folders_it_made_and_keeps_the_one_that_was_there(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from softprop_data.commands import simulate as simulate_command

    def interrupt_after_a_frame(*_: object) -> object:
        def advance(count: int) -> None:
            raise KeyboardInterrupt

        return advance

    monkeypatch.setattr(simulate_command, "progress", interrupt_after_a_frame)
    kept = tmp_path / "mine"
    kept.mkdir()
    output = kept / "made" / "deeper" / "sim.h5"
    args = ["simulate", "--body", "finger", "--frames", "3", "--sessions", "1", "--image-size", "16"]
    result = run_cli([*args, "--depth-size", "48x36", "--workers", "1", "-o", output])
    assert result.exit_code == 130, result.output
    assert kept.is_dir() and list(kept.iterdir()) == []


def test_a_failed_command_never_removes_a_folder_that_holds_something(tmp_path: Path) -> None:
    from softprop_data._atomic import OutputFolders

    folders = OutputFolders()
    folders.add(tmp_path / "a" / "b" / "out.h5")
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "note.txt").write_text("someone else's")
    assert folders.remove_empty() == [tmp_path / "a" / "b"]
    assert (tmp_path / "a" / "note.txt").read_text() == "someone else's"
