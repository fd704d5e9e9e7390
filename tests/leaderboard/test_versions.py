"""Boards by metric version and the floor row, as users see them: show, show --json, render, import, submit."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner, Result
from leaderboard.board_builders import CURRENT, LEGACY, Scene, fake_entry, make_scene, write_submission

from softprop_data.cli import main
from softprop_data.leaderboard.entries import entry_file_name, read_entry_file
from softprop_data.leaderboard.render import write_board
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.leaderboard.versions import FLOOR_LABEL, LEGACY_LABEL, NO_TRUTH

BOARD = [
    fake_entry("knn", 5.0),  # 1.0, as the published reference entries were scored
    fake_entry("knn", 6.0, version=CURRENT, floor=1.0, board_floor=1.25),  # the same predictions under 1.1
    fake_entry("deepsoro", 8.0, version=CURRENT, floor=1.0, board_floor=1.25),
    fake_entry("rest", 9.0, version=CURRENT, dataset="plain", fingerprint="d" * 64),  # no truth: no floor
]


def _run(*arguments: str | Path) -> Result:
    return CliRunner().invoke(main, [str(argument) for argument in arguments])


@pytest.fixture
def store(tmp_path: Path) -> Path:
    path = tmp_path / "lb.sqlite"
    with LeaderboardStore(path) as opened:
        opened.add_many(BOARD)
    return path


def test_show_prints_boards_in_the_pages_groups_with_the_floor_row_unranked_and_labels_1_0(store: Path) -> None:
    result = _run("leaderboard", "show", "--store", store)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    titles = [line for line in lines if not line.startswith(" ")]
    assert titles[0].startswith("toy / toy-session-0 · softprop-metrics/1.0")  # legacy before other, as on the page
    assert titles[1].startswith("plain / toy-session-0 · softprop-metrics/1.1")
    assert titles[2].startswith("toy / toy-session-0 · softprop-metrics/1.1")
    assert lines[1] == f"  {LEGACY_LABEL}" and lines[lines.index(titles[1]) + 1] == f"  {NO_TRUTH}"
    floor = [line for line in lines if FLOOR_LABEL in line]
    assert len(floor) == 1 and floor[0].split()[0] == "—" and "1.2500" in floor[0]
    toy = lines[lines.index(titles[2]) :]
    assert [line.split()[0] for line in toy[2:]] == ["1", "2", "—"]  # knn, deepsoro, then the floor


def test_show_json_lists_entries_only_each_naming_its_boards_floor(store: Path) -> None:
    result = _run("leaderboard", "show", "--store", store, "--json")
    assert result.exit_code == 0, result.output
    shown = json.loads(result.output)
    assert len(shown) == len(BOARD) and FLOOR_LABEL not in [item["method"] for item in shown]
    by_version = {(item["dataset"], item["metric_version"], item["method"]): item for item in shown}
    on_truth = by_version[("toy", CURRENT, "knn")]
    assert on_truth["floor"] == {"label": FLOOR_LABEL, "points": 10000, "value": 1.25} and on_truth["rank"] == 1
    assert by_version[("plain", CURRENT, "rest")]["floor_note"] == NO_TRUTH
    legacy = by_version[("toy", LEGACY, "knn")]
    assert legacy["rank"] == 1 and legacy["version_label"] == LEGACY_LABEL and legacy["floor"] is None


def test_show_by_a_metric_that_1_0_lacks_says_so_on_the_1_0_board(store: Path) -> None:
    for metric in ("hd95_mm.mean", "visible_hd95_mm.mean"):
        result = _run("leaderboard", "show", "--store", store, "--metric", metric)
        assert result.exit_code == 0, result.output
        assert f"{metric.split('.')[0]} is not in softprop-metrics/1.0: this board is not ranked by {metric}" in (
            result.output
        )
    shown = json.loads(_run("leaderboard", "show", "--store", store, "--metric", "hd95_mm.mean", "--json").output)
    legacy = [item for item in shown if item["metric_version"] == LEGACY]
    assert [(item["rank"], item["value"]) for item in legacy] == [(None, None)]
    assert [item["method"] for item in shown if item["dataset"] == "toy" and item["rank"]] == ["knn", "deepsoro"]


def test_the_rendered_page_puts_1_0_boards_under_legacy_the_floor_outside_the_ranking_and_labels_1_0(
    tmp_path: Path,
) -> None:
    write_board(BOARD, tmp_path)
    readme = (tmp_path / "README.md").read_text()
    groups = [line for line in readme.splitlines() if line.startswith("## ")]
    assert groups == ["## legacy", "## other", "## How the numbers are made"]  # no preset here: legacy, then other
    headings = [line for line in readme.splitlines() if line.startswith("### ")]
    assert [heading.endswith(CURRENT) for heading in headings] == [False, True, True]
    legacy_board = readme[readme.index(headings[0]) : readme.index(headings[1])]
    escaped = LEGACY_LABEL.replace("_", "\\_")  # Markdown shows legacy_deepsoro as it is
    assert f"**{escaped}**" in legacy_board and FLOOR_LABEL not in legacy_board
    truth_board = readme[readme.index(headings[2]) : readme.index(groups[-1])]
    assert f"| — | *{FLOOR_LABEL}* | — | 1.250 |" in truth_board and "HD95 mean (mm)" in truth_board
    assert f"**{NO_TRUTH}**" in readme[readme.index(headings[1]) : readme.index(headings[2])]
    page = (tmp_path / "index.html").read_text()
    assert page.count('<tfoot><tr class="floor reference">') == 1 and page.count('<line class="floor"') == 1
    assert page.index(f"toy / toy-session-0 · {LEGACY}") < page.index(f"toy / toy-session-0 · {CURRENT}")
    assert f'<p class="note">{LEGACY_LABEL}</p>' in page and f'<p class="note">{NO_TRUTH}</p>' in page


def test_1_0_and_1_1_entries_publish_as_two_files_and_import_rebuilds_both_with_the_floor(tmp_path: Path) -> None:
    site = tmp_path / "site"
    write_board(BOARD, site)
    files = sorted(path.name for path in (site / "entries").glob("*.json"))
    assert len(files) == len(BOARD) and entry_file_name(BOARD[0]) in files
    assert entry_file_name(BOARD[1]) == entry_file_name(BOARD[0]).removesuffix(".json") + "--metrics-1.1.json"
    documents = {name: json.loads((site / "entries" / name).read_text()) for name in files}
    assert documents[entry_file_name(BOARD[0])]["version"] == "1.0.0"
    assert "scoring_fingerprint" not in documents[entry_file_name(BOARD[0])]
    assert documents[entry_file_name(BOARD[1])]["version"] == "1.1.0"
    assert documents[entry_file_name(BOARD[1])]["board_floor"]["points"] == 10000
    rebuilt = tmp_path / "rebuilt.sqlite"
    result = _run("leaderboard", "import", site / "entries", "--store", rebuilt, "--json")
    assert result.exit_code == 0 and json.loads(result.output)["added"] == len(BOARD), result.output
    again = tmp_path / "again"
    assert _run("leaderboard", "render", "--store", rebuilt, "-o", again).exit_code == 0
    for name in ("README.md", "index.html"):
        assert (again / name).read_text() == (site / name).read_text()
    assert read_entry_file(site / "entries" / entry_file_name(BOARD[1])) == BOARD[1]


# -- submit: the floor row, computed once per board ---------------------------------------


@pytest.fixture(scope="module")
def truth_scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("truth"), truth=True)


def _submit(scene: Scene, store: Path, submission: Path, method: str) -> Result:
    arguments = ["leaderboard", "submit", scene.dataset, "--split", scene.split, "--submission", submission]
    return _run(*arguments, "--method", method, "--store", store, "--json")


def test_submit_scores_the_floor_row_once_per_board_and_every_entry_carries_it(
    truth_scene: Scene, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[Any, ...]] = []
    submit_module = importlib.import_module("softprop_data.leaderboard.submit")
    real = submit_module._score_floor

    def counted(*arguments: Any) -> Any:
        calls.append(arguments)
        return real(*arguments)

    monkeypatch.setattr(submit_module, "_score_floor", counted)
    store = tmp_path / "lb.sqlite"
    shown = []
    for shift in (1.0, 3.0):
        result = _submit(truth_scene, store, write_submission(truth_scene, tmp_path / f"p{shift}.h5", shift), "m")
        assert result.exit_code == 0, result.output
        shown.append(json.loads(result.output))
    assert len(calls) == 1 and calls[0][2] == "test"  # the second submission found the board's row
    first, second = shown
    assert first["results"]["floor"] is not None and first["board_floor"]["points"] == 10000
    assert second["board_floor"] == first["board_floor"]
    assert first["scoring_fingerprint"] == second["scoring_fingerprint"] == first["results"]["scoring_fingerprint"]
    assert first["results"]["floor"]["points"] == "as submitted"  # the results' own floor is another thing
    floor = first["board_floor"]["metrics"]["hausdorff_mm"]["mean"]
    text = _run("leaderboard", "show", "--store", store)
    assert text.exit_code == 0 and text.output.count(FLOOR_LABEL) == 1, text.output
    (row,) = [line for line in text.output.splitlines() if FLOOR_LABEL in line]
    assert row.split()[0] == "—" and f"{floor:.4f}" in row
