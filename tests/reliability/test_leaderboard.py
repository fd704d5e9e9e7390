"""The leaderboard under careless and hostile use: render owns its files only, reading never writes, entries checked.

Refusals go through ``refused``: the exit code, one line naming the path (and the field), every
input byte-identical (for a store: the SQLite file and its ``-wal``/``-shm`` siblings, present or not).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sqlite3
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from leaderboard.board_builders import CURRENT, Scene, fake_entry, make_scene, write_submission
from reliability.refusal import fingerprint_inputs, refused, run_cli

from softprop_data.leaderboard import store as store_module
from softprop_data.leaderboard.entries import Entry, entry_file_name, entry_text
from softprop_data.leaderboard.published import MANIFEST_NAME
from softprop_data.leaderboard.render import write_board
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.leaderboard.versions import ENTRY_VERSIONS

REPOSITORY = Path(__file__).resolve().parents[2]
SIDECARS = ("", "-wal", "-shm", "-journal")


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("board"))


def _store(path: Path, *entries: Entry) -> Path:
    with LeaderboardStore(path) as opened:
        opened.add_many(list(entries) or [fake_entry("knn", 5.0), fake_entry("rest", 9.0)])
    return path


def _store_files(path: Path) -> list[Path]:
    """The store and every sibling SQLite may make; ``fingerprint_inputs`` records the missing ones as missing."""
    return [path.with_name(path.name + suffix) for suffix in SIDECARS]


def _strict(text: str) -> Any:
    def refuse(constant: str) -> None:
        raise ValueError(f"bare {constant} in JSON")

    return json.loads(text, parse_constant=refuse)


@contextlib.contextmanager
def _read_only_folder(folder: Path) -> Iterator[None]:
    """``folder`` made read-only: chmod for a normal user, the immutable attribute for root (skip without it)."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(0o755)
        return
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode:
        pytest.skip("running as root where chattr +i is unavailable: no way to make a folder read-only for root")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(folder)], check=True)


# -- render owns what it writes -----------------------------------------------------------


def _render(store: Path, output: Path, *extra: str) -> list[str | Path]:
    return ["leaderboard", "render", "--store", store, "-o", output, *extra]


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("README.md", "# My project\n\nHand-written notes.\n"),
        ("index.html", "<!DOCTYPE html><html><body>my own page</body></html>\n"),
        (MANIFEST_NAME, "{not a manifest"),
        ("entries/notes.txt", "keep me\n"),
        ("entries/other--board--x--000000000000.json", '{"format": "something else"}\n'),
    ],
)
def test_render_refuses_to_replace_or_delete_a_file_it_did_not_write(tmp_path: Path, name: str, content: str) -> None:
    store, site = _store(tmp_path / "lb.sqlite"), tmp_path / "site"
    (site / "entries").mkdir(parents=True)
    (site / name).write_text(content)
    (site / "presets").mkdir()
    (site / "presets" / "toy.json").write_text("{}")
    refused(_render(store, site), exit_code=2, names=[site / name, "--overwrite"], inputs=[site, *_store_files(store)])


def test_render_refuses_a_page_it_once_wrote_that_was_edited_by_hand(tmp_path: Path) -> None:
    store, site = _store(tmp_path / "lb.sqlite"), tmp_path / "site"
    write_board([fake_entry("knn", 5.0)], site)
    (site / "README.md").write_text("# Our results\n\nEdited by hand.\n")
    refused(_render(store, site), exit_code=2, names=[site / "README.md"], inputs=[site, *_store_files(store)])


def test_render_refuses_a_folder_where_a_page_goes_even_with_overwrite(tmp_path: Path) -> None:
    store, site = _store(tmp_path / "lb.sqlite"), tmp_path / "site"
    (site / "index.html").mkdir(parents=True)
    (site / "index.html" / "keep.txt").write_text("mine")
    for extra in ((), ("--overwrite",)):
        refused(_render(store, site, *extra), exit_code=2, names=[site / "index.html"], inputs=[site])


def test_render_with_overwrite_replaces_foreign_pages_and_entries_but_keeps_other_siblings(tmp_path: Path) -> None:
    store, site = _store(tmp_path / "lb.sqlite"), tmp_path / "site"
    (site / "entries").mkdir(parents=True)
    (site / "README.md").write_text("# Mine\n")
    (site / "entries" / "notes.txt").write_text("stale")
    (site / "presets").mkdir()
    (site / "presets" / "toy.split.json").write_text('{"kept": true}')
    result = run_cli(_render(store, site, "--overwrite"))
    assert result.exit_code == 0, result.output
    assert (site / "README.md").read_text().startswith("# softprop-data leaderboard")
    assert not (site / "entries" / "notes.txt").exists() and len(list((site / "entries").glob("*.json"))) == 2
    assert (site / "presets" / "toy.split.json").read_text() == '{"kept": true}'


def test_render_adopts_its_own_folder_by_manifest_and_drops_entries_no_longer_stored(tmp_path: Path) -> None:
    site = tmp_path / "site"
    (site / "presets").mkdir(parents=True)
    (site / "presets" / "a.txt").write_text("kept")
    store = _store(tmp_path / "first.sqlite", fake_entry("knn", 5.0), fake_entry("rest", 9.0))
    assert run_cli(_render(store, site)).exit_code == 0
    manifest = _strict((site / MANIFEST_NAME).read_text())
    assert manifest["format"] == "softprop-leaderboard-render"
    listed = {str(site / name) for name in manifest["files"]}
    written = {key for key in fingerprint_inputs([site]) if MANIFEST_NAME not in key and "presets" not in key}
    assert listed == written
    for name, sha in manifest["files"].items():
        assert fingerprint_inputs([site / name])[str(site / name)] == sha
    smaller = _store(tmp_path / "second.sqlite", fake_entry("knn", 5.0))
    result = run_cli(_render(smaller, site))
    assert result.exit_code == 0, result.stderr
    assert [path.name for path in (site / "entries").iterdir()] == [entry_file_name(fake_entry("knn", 5.0))]
    assert (site / "presets" / "a.txt").read_text() == "kept"


def test_render_adopts_the_committed_leaderboard_folder_by_its_format(tmp_path: Path) -> None:
    site = tmp_path / "leaderboard"
    shutil.copytree(REPOSITORY / "leaderboard", site, ignore=shutil.ignore_patterns("*.sqlite*", MANIFEST_NAME))
    before = fingerprint_inputs([site])
    store = tmp_path / "rebuilt.sqlite"
    assert run_cli(["leaderboard", "import", site / "entries", "--store", store]).exit_code == 0
    result = run_cli(_render(store, site))
    assert result.exit_code == 0, result.stderr
    after = fingerprint_inputs([site])
    assert after.pop(str(site / MANIFEST_NAME)) and after == before  # the same pages and entries, now with a manifest


# -- read-only commands only read ---------------------------------------------------------


def _show(store: Path, *extra: str) -> list[str | Path]:
    return ["leaderboard", "show", "--store", store, *extra]


def test_show_refuses_an_empty_file_and_leaves_it_empty(tmp_path: Path) -> None:
    store = tmp_path / "empty.sqlite"
    store.touch()
    for command in (_show(store), _render(store, tmp_path / "site")):
        refused(command, exit_code=1, names=[store, "not a leaderboard store"], inputs=_store_files(store))
    assert store.stat().st_size == 0 and not (tmp_path / "site").exists()


def test_show_render_and_import_refuse_a_foreign_sqlite_file_without_switching_it_to_wal(tmp_path: Path) -> None:
    store = tmp_path / "notes.sqlite"
    connection = sqlite3.connect(store)
    connection.execute("CREATE TABLE notes (text TEXT)")
    connection.execute("INSERT INTO notes VALUES ('mine')")
    connection.commit()
    connection.close()
    entries = tmp_path / "site" / "entries"
    write_board([fake_entry("knn", 5.0)], entries.parent)
    for command in (
        _show(store),
        _render(store, tmp_path / "out"),
        ["leaderboard", "import", entries, "--store", store],
    ):
        refused(command, exit_code=1, names=[store, "not a leaderboard store"], inputs=_store_files(store))
    assert store.read_bytes()[18:20] == b"\x01\x01"  # still a rollback-journal file, never WAL


def test_every_leaderboard_command_refuses_a_fifo_as_its_store_without_waiting(tmp_path: Path) -> None:
    store = tmp_path / "fifo.sqlite"
    os.mkfifo(store)
    entries = tmp_path / "site" / "entries"
    write_board([fake_entry("knn", 5.0)], entries.parent)
    for command in (_show(store), ["leaderboard", "import", entries, "--store", store]):
        refused(command, exit_code=1, names=[store, "not a regular file"], inputs=[])


def test_show_on_a_missing_store_creates_nothing(tmp_path: Path) -> None:
    store = tmp_path / "nowhere" / "lb.sqlite"
    refused(_show(store), exit_code=1, names=[store], inputs=[])
    assert not store.parent.exists()


def test_show_reads_a_checkpointed_store_without_leaving_wal_or_shm_files(tmp_path: Path) -> None:
    store = _store(tmp_path / "odd name ?#%" / "lb.sqlite")  # the read-only URI quotes what SQLite would parse
    before = fingerprint_inputs(_store_files(store))
    result = run_cli(_show(store, "--json"))
    assert result.exit_code == 0, result.stderr
    assert [item["method"] for item in _strict(result.stdout)] == ["knn", "rest"]
    assert fingerprint_inputs(_store_files(store)) == before


def test_show_sees_rows_still_in_the_wal_of_a_live_writer_through_mode_ro(tmp_path: Path) -> None:
    store = _store(tmp_path / "lb.sqlite")
    with LeaderboardStore(store) as writer:
        writer.add(fake_entry("newest", 1.0))
        assert store.with_name("lb.sqlite-wal").stat().st_size > 0
        result = run_cli(_show(store, "--json"))
    assert result.exit_code == 0, result.stderr
    assert [item["method"] for item in _strict(result.stdout)] == ["newest", "knn", "rest"]


def test_show_and_render_read_a_store_in_a_read_only_folder(tmp_path: Path) -> None:
    folder = tmp_path / "media"
    store = _store(folder / "lb.sqlite")
    store.with_name("lb.sqlite-wal").touch()  # a leftover empty log without -shm: mode=ro cannot open it here
    before = fingerprint_inputs(_store_files(store))
    with _read_only_folder(folder):
        shown = run_cli(_show(store, "--json"))
        rendered = run_cli(_render(store, tmp_path / "site"))
    assert shown.exit_code == 0, shown.stderr
    assert [item["method"] for item in _strict(shown.stdout)] == ["knn", "rest"]
    assert rendered.exit_code == 0, rendered.stderr
    assert fingerprint_inputs(_store_files(store)) == before


def test_the_read_only_open_falls_back_to_immutable_where_mode_ro_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = _store(tmp_path / "lb.sqlite")
    store.with_name("lb.sqlite-wal").touch()  # so mode=ro is tried first
    real = store_module._read_only_uri

    def broken_mode_ro(path: Path, mode: str) -> str:
        return real(tmp_path / "missing" / "x.sqlite", mode) if mode == "mode=ro" else real(path, mode)

    monkeypatch.setattr(store_module, "_read_only_uri", broken_mode_ro)
    result = run_cli(_show(store, "--json"))
    assert result.exit_code == 0, result.stderr
    assert len(_strict(result.stdout)) == 2


def test_a_failed_submit_leaves_no_new_store_behind(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "new" / "lb.sqlite"
    claimed = tmp_path / "results.json"
    claimed.write_text(json.dumps({"hausdorff_mm": {"mean": 0.0}}))
    arguments = ["leaderboard", "submit", scene.dataset, "--split", scene.split, "--submission", claimed]
    refused([*arguments, "--method", "cheat", "--store", store], exit_code=1, names=[claimed], inputs=[claimed])
    assert not store.parent.exists()


# -- one bad entry never breaks the board -------------------------------------------------


def _entries_folder(tmp_path: Path, change: Callable[[dict[str, Any]], None]) -> tuple[Path, Path]:
    """A folder of two good entries and one changed by ``change``; returns (folder, the bad file)."""
    folder = tmp_path / "entries"
    folder.mkdir()
    for entry in (fake_entry("knn", 5.0), fake_entry("rest", 9.0)):
        (folder / entry_file_name(entry)).write_text(entry_text(entry))
    document = json.loads(entry_text(fake_entry("bad", 7.0)))
    change(document)
    bad = folder / "toy--toy-session-0--bad--626164000000.json"
    bad.write_text(json.dumps(document))
    return folder, bad


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(document: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        for name in parents:
            document = document[name]
        document[last] = value

    return change


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("results.chamfer_mm", "x"),
        ("results.by_session", "abc"),
        ("results.hausdorff_mm.mean", "fast"),
        ("results.by_session.hausdorff_mm.s01", [1, 2]),
        ("runtime_ms_per_frame", "quick"),
        ("method", 5),
        ("dataset_fingerprint", "../../etc"),
        ("submitted_utc", "yesterday"),
    ],
)
def test_import_refuses_an_entry_that_breaks_the_schema_naming_the_file_and_field(
    tmp_path: Path, field: str, value: Any
) -> None:
    folder, bad = _entries_folder(tmp_path, _set(field, value))
    store = _store(tmp_path / "lb.sqlite", fake_entry("old", 3.0))
    command = ["leaderboard", "import", folder, "--store", store]
    refused(command, exit_code=1, names=[bad, f"field {field}"], inputs=[folder, *_store_files(store)])


@pytest.mark.parametrize(
    ("content", "names"),
    [
        (b"[" * 100_000, ["nested too deeply"]),
        (b"\xff\xfe not text", ["not UTF-8"]),
        (b'{"format": "softprop-leaderboard-entry", "version": "1.0.0"', ["not valid JSON"]),
        (b'{"format": "softprop-leaderboard-entry", "version": "1.0.0", "extra": 1}', ["field (the whole entry)"]),
    ],
)
def test_import_refuses_an_unreadable_entry_on_one_line_before_storing_anything(
    tmp_path: Path, content: bytes, names: list[str]
) -> None:
    folder, _ = _entries_folder(tmp_path, lambda document: None)
    bad = folder / "zz.json"
    bad.write_bytes(content)
    store = tmp_path / "lb.sqlite"
    refused(["leaderboard", "import", folder, "--store", store], exit_code=1, names=[bad, *names], inputs=[folder])
    assert not store.exists()


def test_import_refuses_a_fifo_or_an_oversized_file_named_like_an_entry(tmp_path: Path) -> None:
    folder, _ = _entries_folder(tmp_path, lambda document: None)
    fifo = folder / "fifo.json"
    os.mkfifo(fifo)
    command = ["leaderboard", "import", folder, "--store", tmp_path / "lb.sqlite"]
    refused(command, exit_code=1, names=[fifo, "not a regular file"], inputs=[])
    fifo.unlink()
    huge = folder / "huge.json"
    with huge.open("wb") as handle:
        handle.truncate(17 * 1024 * 1024)
    refused(command, exit_code=1, names=[huge, "limit"], inputs=[folder])
    assert not (tmp_path / "lb.sqlite").exists()


def _break_row(store: Path, method: str, results: str) -> None:
    connection = sqlite3.connect(store)
    connection.execute("UPDATE entries SET results_json = ? WHERE method = ?", (results, method))
    connection.commit()
    connection.close()


def test_show_leaves_out_a_stored_entry_that_breaks_the_schema_and_says_which(tmp_path: Path) -> None:
    store = _store(tmp_path / "lb.sqlite", fake_entry("knn", 5.0), fake_entry("bad", 7.0), fake_entry("rest", 9.0))
    results = json.loads(entry_text(fake_entry("bad", 7.0)))["results"]
    _break_row(store, "bad", json.dumps({**results, "chamfer_mm": "x"}))
    before = fingerprint_inputs(_store_files(store))
    result = run_cli(_show(store))
    assert result.exit_code == 0, result.stderr
    assert "knn" in result.stdout and "rest" in result.stdout and "bad" not in result.stdout
    warnings = result.stderr.splitlines()
    assert len(warnings) == 1 and "entry 2 ('bad')" in warnings[0] and "results.chamfer_mm" in warnings[0]
    assert fingerprint_inputs(_store_files(store)) == before


@pytest.mark.parametrize("results", ['{"by_session": "abc"}', "[" * 100_000, "not json"])
def test_render_refuses_a_store_holding_a_bad_entry_and_writes_nothing(tmp_path: Path, results: str) -> None:
    store = _store(tmp_path / "lb.sqlite", fake_entry("knn", 5.0), fake_entry("bad", 7.0))
    _break_row(store, "bad", results)
    site = tmp_path / "site"
    refused(_render(store, site), exit_code=1, names=[store, "entry 2"], inputs=_store_files(store))
    assert not site.exists()


def test_published_entries_are_strict_json_with_null_where_a_score_is_nan(tmp_path: Path) -> None:
    entry = fake_entry("knn", 5.0)
    results = {
        **entry.results,
        "relative_error": math.nan,
        "chamfer_mm": {**entry.results["chamfer_mm"], "p95": math.nan},
    }
    site = tmp_path / "site"
    write_board([Entry(**{**entry.__dict__, "runtime_ms_per_frame": math.nan, "results": results})], site)
    store = _store(tmp_path / "lb.sqlite", entry)
    _break_row(store, "knn", json.dumps(results))  # a store written before NaN became null holds a bare NaN
    for output in (site, tmp_path / "from-store"):
        if output != site:
            assert run_cli(_render(store, output)).exit_code == 0
        (published,) = (output / "entries").glob("*.json")
        document = _strict(published.read_text())
        assert document["results"]["relative_error"] is None and document["results"]["chamfer_mm"]["p95"] is None
        _strict((output / MANIFEST_NAME).read_text())
    assert (
        document["runtime_ms_per_frame"] == 2.0
        and _strict((site / "entries" / published.name).read_text())["runtime_ms_per_frame"] is None
    )
    shown = run_cli(_show(store, "--json"))
    assert shown.exit_code == 0 and _strict(shown.stdout)[0]["method"] == "knn"
    assert run_cli(["leaderboard", "import", site / "entries", "--store", tmp_path / "rebuilt.sqlite"]).exit_code == 0


# -- outputs that are inputs, and submissions trained on another split --------------------


@pytest.mark.parametrize("option", ["-o", "--labels-out"])
@pytest.mark.parametrize("target", ["dataset", "split", "split-link"])
def test_export_public_never_writes_over_its_dataset_or_split(
    scene: Scene, tmp_path: Path, option: str, target: str
) -> None:
    path = scene.dataset if target == "dataset" else scene.split
    if target == "split-link":
        path = tmp_path / "link.json"
        path.symlink_to(scene.split)
    outputs = {"-o": tmp_path / "public.h5", "--labels-out": tmp_path / "labels.h5", option: path}
    command = ["export-public", scene.dataset, "--split", scene.split, "--overwrite"]
    command += ["-o", outputs["-o"], "--labels-out", outputs["--labels-out"]]
    refused(command, exit_code=2, names=[path], inputs=[scene.dataset, scene.split])


def _submit(scene: Scene, submission: Path, store: Path) -> list[str | Path]:
    arguments = ["leaderboard", "submit", scene.dataset, "--split", scene.split, "--submission", submission]
    return [*arguments, "--method", "trained", "--store", store]


def test_submit_refuses_predictions_of_a_model_trained_on_another_split(scene: Scene, tmp_path: Path) -> None:
    other = "ab" * 32
    submission = write_submission(scene, tmp_path / "p.h5", 1.0, training_split_sha256=other)
    store = tmp_path / "lb.sqlite"
    names = [submission, other[:12], scene.split_sha[:12]]
    refused(_submit(scene, submission, store), exit_code=1, names=names, inputs=[submission, scene.split])
    assert not store.exists()


def test_submit_accepts_predictions_trained_on_the_board_split_or_not_saying(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    for index, trained_on in enumerate((scene.split_sha, None)):
        submission = write_submission(scene, tmp_path / f"p{index}.h5", 1.0 + index, training_split_sha256=trained_on)
        result = run_cli(_submit(scene, submission, store))
        assert result.exit_code == 0, result.stderr
    with LeaderboardStore(store, read_only=True) as opened:
        assert len(opened.entries()) == 2


def test_the_entry_schemas_are_valid_json_schema_and_accept_every_published_entry_by_its_version() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schemas = {
        version: json.loads((REPOSITORY / "schemas" / name).read_text()) for version, name in ENTRY_VERSIONS.items()
    }
    for schema in schemas.values():
        jsonschema.Draft202012Validator.check_schema(schema)
    published = sorted((REPOSITORY / "leaderboard" / "entries").glob("*.json"))
    assert published
    for path in published:
        document = _strict(path.read_text())
        jsonschema.validate(document, schemas[document["version"]])
    for entry in (fake_entry("knn", 5.0), fake_entry("knn", 5.0, version=CURRENT, floor=1.0, board_floor=1.0)):
        jsonschema.validate(json.loads(entry_text(entry)), schemas[entry.version])
    jsonschema.validate(json.loads(entry_text(fake_entry("knn", 5.0, version=CURRENT))), schemas["1.1.0"])


# -- metric versions: a 1.0 results file where 1.1 is needed ----------------------------------


def _one_entry_folder(tmp_path: Path, document: dict[str, Any]) -> tuple[Path, Path]:
    folder = tmp_path / "entries"
    folder.mkdir()
    bad = folder / "toy--toy-session-0--knn--6b6e6e000000--metrics-1.1.json"
    bad.write_text(json.dumps(document))
    return folder, bad


def _legacy_results_in_a_1_1_entry(document: dict[str, Any]) -> None:
    document["results"] = json.loads(entry_text(fake_entry("knn", 5.0)))["results"]


def _legacy_results_claiming_1_1(document: dict[str, Any]) -> None:
    _legacy_results_in_a_1_1_entry(document)
    document["results"]["metric_version"] = CURRENT


def _legacy_entry_claiming_1_1(document: dict[str, Any]) -> None:
    document.update(version="1.0.0")


@pytest.mark.parametrize(
    ("change", "names"),
    [
        (_legacy_results_in_a_1_1_entry, ["softprop-metrics/1.0", "re-score", "softprop-data score"]),
        (_legacy_results_claiming_1_1, ["softprop-metrics/1.1", "re-score", "softprop-data score"]),
        (_set("metric_version", "softprop-metrics/1.0"), ["a 1.1 entry needs softprop-metrics/1.1", "re-score"]),
        (_legacy_entry_claiming_1_1, ["format 1.0.0 holds softprop-metrics/1.0 results only"]),
        (_set("scoring_fingerprint", "d" * 64), ["field scoring_fingerprint", "is not the results'"]),
        (_set("version", "1.3.0"), ["entry format version '1.3.0'", "upgrade softprop-data"]),
        (_set("board_floor", {"points": 10000}), ["field board_floor"]),
    ],
)
def test_import_refuses_an_entry_whose_results_are_not_of_its_version_on_one_line(
    tmp_path: Path, change: Callable[[dict[str, Any]], None], names: list[str]
) -> None:
    document = json.loads(entry_text(fake_entry("knn", 5.0, version=CURRENT, floor=1.0, board_floor=1.0)))
    change(document)
    folder, bad = _one_entry_folder(tmp_path, document)
    store = tmp_path / "lb.sqlite"
    refused(["leaderboard", "import", folder, "--store", store], exit_code=1, names=[bad, *names], inputs=[folder])
    assert not store.exists()


def test_import_takes_1_0_and_1_1_entry_files_together_each_by_its_own_schema(tmp_path: Path) -> None:
    entries = [fake_entry("knn", 5.0), fake_entry("knn", 6.0, version=CURRENT, floor=1.0, board_floor=1.0)]
    folder = tmp_path / "entries"
    folder.mkdir()
    for entry in entries:
        (folder / entry_file_name(entry)).write_text(entry_text(entry))
    store = tmp_path / "lb.sqlite"
    result = run_cli(["leaderboard", "import", folder, "--store", store, "--json"])
    assert result.exit_code == 0 and _strict(result.stdout)["added"] == 2, result.stderr
    with LeaderboardStore(store, read_only=True) as opened:
        assert sorted((entry for _, entry in opened.entries()), key=lambda entry: entry.version) == entries


def test_a_stored_1_1_row_with_a_broken_floor_is_left_out_of_show_and_stops_render(tmp_path: Path) -> None:
    good = fake_entry("knn", 5.0, version=CURRENT, floor=1.0, board_floor=1.0)
    store = _store(tmp_path / "lb.sqlite", good, fake_entry("bad", 7.0, version=CURRENT, floor=1.0, board_floor=1.0))
    connection = sqlite3.connect(store)
    connection.execute("UPDATE entries SET board_floor_json = ? WHERE method = 'bad'", ('{"points": "many"}',))
    connection.commit()
    connection.close()
    result = run_cli(_show(store))
    assert result.exit_code == 0 and "knn" in result.stdout and "bad" not in result.stdout
    assert "entry 2 ('bad')" in result.stderr and "board_floor" in result.stderr
    refused(_render(store, tmp_path / "site"), exit_code=1, names=[store, "entry 2"], inputs=_store_files(store))
