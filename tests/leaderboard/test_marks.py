"""leaderboard mark-reference: flag stored entries as reference rows by explicit identity, then render and import.

The entries here stand for the published v1 and v2 knn and rest entries: format 1.1.0, submitted before
the reference flag existed, and too costly to score again.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from click.testing import Result
from leaderboard.board_builders import CURRENT, fake_entry
from reliability.refusal import fingerprint_inputs, refused, run_cli

from softprop_data.leaderboard.entries import Entry, entry_file_name
from softprop_data.leaderboard.published import MANIFEST_NAME
from softprop_data.leaderboard.store import LeaderboardStore

V2_TOY = {"dataset": "sim-toy-seed22", "split": "toy-v2-official", "fingerprint": "2" * 64, "version": CURRENT}
KNN = fake_entry("knn", 6.0, board_floor=1.25, **V2_TOY)
DEEPSORO = fake_entry("deepsoro", 5.0, board_floor=1.25, **V2_TOY)
LEGACY_KNN = fake_entry("knn", 7.0, dataset="sim-toy-seed2", split="toy-v1-official", fingerprint="1" * 64)
BADGED = re.compile(r'<td class="text method"[^>]*>([^<]*)<span class="badge">reference</span></td>')
"""An entry's method cell with the reference badge (the floor row has its own)."""


@pytest.fixture
def published(tmp_path: Path) -> tuple[Path, Path]:
    """(a store, the folder render made of it): two 1.1.0 entries on toy-v2's board and a 1.0.0 one on toy-v1's."""
    store, site = tmp_path / "lb.sqlite", tmp_path / "site"
    with LeaderboardStore(store) as opened:
        opened.add_many([KNN, DEEPSORO, LEGACY_KNN])
    assert _run("render", "--store", store, "-o", site).exit_code == 0
    return store, site


def _run(*arguments: str | Path) -> Result:
    return run_cli(["leaderboard", *arguments])


def _mark(store: Path, *arguments: str | Path) -> Result:
    return _run("mark-reference", "--store", store, *arguments)


def _stored(store: Path) -> dict[str, Entry]:
    with LeaderboardStore(store, read_only=True) as opened:
        return {entry_file_name(entry): entry for _, entry in opened.entries()}


def test_marking_a_1_1_entry_badges_it_render_writes_it_as_1_2_and_import_restores_the_flag(
    published: tuple[Path, Path], tmp_path: Path
) -> None:
    store, site = published
    knn_file = site / "entries" / entry_file_name(KNN)
    assert json.loads(knn_file.read_text())["version"] == "1.1.0" and not BADGED.findall(
        (site / "index.html").read_text()
    )
    names_before = sorted(path.name for path in (site / "entries").iterdir())
    marked = _mark(store, knn_file)
    assert marked.exit_code == 0, marked.output
    assert f"entry 1 ({knn_file.name}): marked a reference row" in marked.output
    rendered = _run("render", "--store", store, "-o", site)  # render still owns its files: the same names
    assert rendered.exit_code == 0, rendered.output
    assert sorted(path.name for path in (site / "entries").iterdir()) == names_before
    manifest = json.loads((site / MANIFEST_NAME).read_text())["files"]
    assert sorted(name for name in manifest if name.startswith("entries/")) == [f"entries/{n}" for n in names_before]
    document = json.loads(knn_file.read_text())
    assert (document["version"], document["reference"], document["viewer"]) == ("1.2.0", True, None)
    assert json.loads((site / "entries" / entry_file_name(DEEPSORO)).read_text())["version"] == "1.1.0"
    page = (site / "index.html").read_text()
    assert BADGED.findall(page) == ["knn"]  # the v2 knn's row only, not the 1.0 knn's
    assert "| knn (reference) |" in (site / "README.md").read_text()
    rebuilt = tmp_path / "rebuilt.sqlite"
    assert _run("import", site / "entries", "--store", rebuilt).exit_code == 0
    assert _stored(rebuilt)[knn_file.name].reference and not _stored(rebuilt)[entry_file_name(DEEPSORO)].reference
    again = tmp_path / "again"
    assert _run("render", "--store", rebuilt, "-o", again).exit_code == 0
    for name in ("README.md", "index.html", f"entries/{knn_file.name}"):
        assert (again / name).read_bytes() == (site / name).read_bytes()


def test_marking_twice_changes_nothing(published: tuple[Path, Path]) -> None:
    store, site = published
    first = json.loads(_mark(store, site / "entries" / entry_file_name(KNN), "--json").output)
    assert first["changed"] == 1 and first["entries"][0]["version"] == "1.2.0"
    before = fingerprint_inputs([store])
    again = _mark(store, entry_file_name(KNN).removesuffix(".json"), "--entry-id", "1", "--json")  # name and id
    assert again.exit_code == 0, again.output
    shown = json.loads(again.output)
    assert shown["changed"] == 0 and [(row["id"], row["changed"]) for row in shown["entries"]] == [(1, False)]
    text = _mark(store, "--entry-id", "1")
    assert text.output.strip().endswith("already a reference row, unchanged")
    assert fingerprint_inputs([store]) == before


def test_unmark_turns_a_marked_entry_back_into_the_1_1_0_file_it_was(published: tuple[Path, Path]) -> None:
    store, site = published
    knn_file = site / "entries" / entry_file_name(KNN)
    original = knn_file.read_bytes()
    assert _mark(store, knn_file).exit_code == 0
    unmarked = _mark(store, knn_file.name, "--unmark")
    assert unmarked.exit_code == 0 and "no longer a reference row" in unmarked.output, unmarked.output
    assert _run("render", "--store", store, "-o", site).exit_code == 0
    assert knn_file.read_bytes() == original


def test_an_entry_the_store_lacks_is_refused_in_one_line_and_no_flag_changes(
    published: tuple[Path, Path], tmp_path: Path
) -> None:
    store, site = published
    knn_file = site / "entries" / entry_file_name(KNN)
    line = refused(
        ["leaderboard", "mark-reference", "--store", store, knn_file, "--entry-id", "99"],
        exit_code=1,
        names=[store, "no entry 99"],
        inputs=[store],
    )
    assert "--entry-id N" in line  # what to give instead; and knn, named first, was not marked either
    refused(
        ["leaderboard", "mark-reference", "--store", store, "knn.json"],
        exit_code=1,
        names=["knn.json", store, "no entry"],
        inputs=[store],
    )
    other = tmp_path / "other.json"
    other.write_text(json.dumps(fake_entry("linear", 5.5, **V2_TOY).to_dict()))
    refused(
        ["leaderboard", "mark-reference", "--store", store, other],
        exit_code=1,
        names=[other, "not in the store", "leaderboard import"],
        inputs=[store],
    )
    refused(
        ["leaderboard", "mark-reference", "--store", store, tmp_path / "gone" / "x.json"],
        exit_code=1,
        names=["no such entry file"],
        inputs=[store],
    )
    refused(
        ["leaderboard", "mark-reference", "--store", store],
        exit_code=2,
        names=[store, "no entry chosen"],
        inputs=[store],
    )
    missing = tmp_path / "none.sqlite"
    refused(
        ["leaderboard", "mark-reference", "--store", missing, "--entry-id", "1"],
        exit_code=1,
        names=[missing, "no leaderboard store"],
        inputs=[],
    )
    assert not missing.exists()
    assert not any(entry.reference for entry in _stored(store).values())


def test_a_1_0_entry_is_refused_naming_it_saying_why_and_what_to_do(published: tuple[Path, Path]) -> None:
    store, site = published
    legacy_file = site / "entries" / entry_file_name(LEGACY_KNN)
    line = refused(
        ["leaderboard", "mark-reference", "--store", store, site / "entries" / entry_file_name(KNN), legacy_file],
        exit_code=1,
        names=[legacy_file],
        inputs=[store, site],
    )
    for words in ("softprop-metrics/1.0", "entry format 1.0.0", "no reference field", "softprop-metrics/1.1 entry"):
        assert words in line
    assert not any(entry.reference for entry in _stored(store).values())  # nothing marked, knn neither
    unmarked = _mark(store, legacy_file, "--unmark")  # it is no reference row: nothing to clear
    assert unmarked.exit_code == 0 and "already not a reference row, unchanged" in unmarked.output
