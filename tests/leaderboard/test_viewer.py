"""The frames behind the numbers: submit picks and stores them, import restores them, render publishes them.

Also what each preset's board says it tests, the groups' order, reference rows by their flag, and the
budgets (200 kB of viewer data per entry, 20 MB for the published folder).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from leaderboard.board_builders import CURRENT, V3_TOY, Scene, fake_entry, fake_viewer, make_scene, write_submission
from reliability.refusal import fingerprint_inputs, refused, run_cli

from softprop_data.format import open_dataset
from softprop_data.leaderboard import render as render_module
from softprop_data.leaderboard import viewer_data
from softprop_data.leaderboard.entries import Entry, entry_file_name, entry_text, read_entry_file
from softprop_data.leaderboard.errors import EntryError, LeaderboardError
from softprop_data.leaderboard.frames import Pick, pick_frames
from softprop_data.leaderboard.groups import BOARD_TESTS, grouped
from softprop_data.leaderboard.published import MANIFEST_NAME
from softprop_data.leaderboard.ranking import boards
from softprop_data.leaderboard.render import write_board
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.leaderboard.viewer_data import MAX_POINTS, SITE_BUDGET, VIEWER_BUDGET, decode_cloud
from softprop_data.simulate.presets import PRESETS

REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("viewer"))


def _rows(values: list[float]) -> list[Pick]:
    return [Pick("", f"s08/{index:06d}", "s08", "kinect0", value) for index, value in enumerate(values)]


def test_the_viewer_shows_the_three_worst_frames_and_the_median_one_by_hausdorff() -> None:
    picked = pick_frames(_rows([5.0, 1.0, 9.0, 3.0, 7.0, 2.0, 8.0, 4.0, 6.0]))
    assert [(pick.pick, pick.hausdorff_mm) for pick in picked] == [
        ("worst", 9.0),
        ("worst", 8.0),
        ("worst", 7.0),
        ("median", 5.0),
    ]
    views = [Pick("", "s08/000000", "s08", view, value) for view, value in (("a", 9.0), ("b", 8.5))]
    picked = pick_frames([*views, *_rows([1.0, 2.0, 3.0, 4.0])[1:]])
    assert [pick.frame_uid for pick in picked[:3]] == ["s08/000000", "s08/000003", "s08/000002"]  # three frames
    assert len({pick.frame_uid for pick in picked}) == 4


def test_submit_stores_the_clouds_as_scored_coloured_by_distance_and_import_restores_them(
    scene: Scene, tmp_path: Path
) -> None:
    store = tmp_path / "lb.sqlite"
    submission = write_submission(scene, tmp_path / "shifted.h5", 3.0)
    command = ["leaderboard", "submit", scene.dataset, "--split", scene.split, "--submission", submission]
    submitted = run_cli([*command, "--method", "shifted", "--store", store, "--reference", "--json"])
    assert submitted.exit_code == 0, submitted.output
    shown = json.loads(submitted.output)
    assert shown["version"] == "1.2.0" and shown["reference"] is True
    with LeaderboardStore(store, read_only=True) as opened:
        ((_, stored),) = opened.entries()
    assert stored.viewer is not None
    frames = stored.viewer["frames"]
    assert [frame["pick"] for frame in frames] == ["worst", "worst", "worst", "median"]
    with open_dataset(scene.dataset) as dataset:
        for frame in frames:
            truth, gaps = decode_cloud(frame["truth"])
            prediction, _ = decode_cloud(frame["prediction"])
            cloud = dataset.cloud(frame["view"], dataset.index_of(frame["frame_uid"]))
            assert cloud is not None and frame["points"] == {"truth": len(cloud), "prediction": len(cloud)}
            # the truth as stored, and the prediction where the scoring placed it: 3 mm along x from it
            assert np.abs(truth - np.asarray(cloud)[: len(truth)]).max() < 0.05
            assert np.abs(prediction - truth - [3.0, 0.0, 0.0]).max() < 0.05
            assert np.all(gaps <= 3.0 + 1e-3) and gaps.max() > 2.0
            assert frame["hausdorff_mm"] == pytest.approx(3.0, abs=1e-3)
    site = tmp_path / "site"
    assert run_cli(["leaderboard", "render", "--store", store, "-o", site]).exit_code == 0
    rebuilt = tmp_path / "rebuilt.sqlite"
    assert run_cli(["leaderboard", "import", site / "entries", "--store", rebuilt]).exit_code == 0
    with LeaderboardStore(rebuilt) as opened:
        ((_, entry),) = opened.entries()
    assert entry.reference and entry.viewer == stored.viewer


def _entry_file(folder: Path, change: Any) -> Path:
    entry = fake_entry("mine", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), **V3_TOY)
    document = json.loads(entry_text(entry))
    change(document["viewer"]["frames"][1])
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / entry_file_name(entry)
    path.write_text(json.dumps(document))
    return path


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda frame: frame["truth"]["origin"].__setitem__(0, float("nan")), "viewer.frames[1].truth.origin"),
        (lambda frame: frame["prediction"].__setitem__("count", MAX_POINTS + 1), "viewer.frames[1].prediction.count"),
        (lambda frame: frame["truth"].__setitem__("count", 599), "viewer.frames[1].truth: xyz holds 1800 values"),
        (lambda frame: frame["truth"].__setitem__("distance", "not base64!"), "viewer.frames[1].truth.distance"),
    ],
    ids=["not finite", "too many points", "points that are not there", "not base64"],
)
def test_import_refuses_an_entry_whose_stored_frames_fail_their_checks_and_stores_nothing(
    tmp_path: Path, change: Any, field: str
) -> None:
    entries = tmp_path / "entries"
    path = _entry_file(entries, change)
    store = tmp_path / "lb.sqlite"
    refused(["leaderboard", "import", entries, "--store", store], exit_code=1, names=[path, field], inputs=[entries])
    assert not store.exists()


def test_import_and_render_refuse_viewer_data_over_the_budget(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    store = tmp_path / "lb.sqlite"
    with LeaderboardStore(store) as opened:
        opened.add(fake_entry("mine", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), **V3_TOY))
    monkeypatch.setattr(viewer_data, "VIEWER_BUDGET", 20_000)  # the fake frames take about 60 kB
    site = tmp_path / "site"
    line = refused(["leaderboard", "render", "--store", store, "-o", site], exit_code=1, names=[store], inputs=[store])
    assert "over the budget of 20,000 per entry" in line and not site.exists()


def test_render_refuses_a_folder_over_the_site_budget_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(render_module, "SITE_BUDGET", 50_000)
    entry = fake_entry("mine", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), **V3_TOY)
    with pytest.raises(LeaderboardError, match=r"over the budget of 50,000; nothing was written"):
        write_board([entry], tmp_path / "site")
    assert not (tmp_path / "site").exists()


def test_render_writes_each_viewer_beside_the_page_listed_in_its_manifest_and_owns_only_those(tmp_path: Path) -> None:
    with_frames = fake_entry("mine", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), **V3_TOY)
    without = fake_entry("old", 6.0, split="toy-v3-interp", **V3_TOY)
    site = tmp_path / "site"
    write_board([with_frames, without], site)
    (viewer,) = sorted((site / "viewers").iterdir())
    assert viewer.name == entry_file_name(with_frames).removesuffix(".json") + ".js"
    assert viewer.stat().st_size <= VIEWER_BUDGET
    manifest = json.loads((site / MANIFEST_NAME).read_text())["files"]
    assert f"viewers/{viewer.name}" in manifest
    page = (site / "index.html").read_text()
    assert f'<script src="viewers/{viewer.name}"></script>' in page and "http" not in page
    assert "No viewer for old: submitted before entries kept their frames" in page
    (site / "viewers" / "notes.txt").write_text("mine")
    foreign = site / "viewers" / "notes.txt"
    inputs = [site]
    with LeaderboardStore(tmp_path / "lb.sqlite") as opened:
        opened.add_many([with_frames, without])
    refused(
        ["leaderboard", "render", "--store", tmp_path / "lb.sqlite", "-o", site],
        exit_code=2,
        names=[foreign, "--overwrite"],
        inputs=inputs,
    )
    foreign.unlink()
    write_board([without], site)  # the entry with frames is gone: so is its viewer, and nothing else is touched
    assert not (site / "viewers").exists() and "viewers/" not in (site / MANIFEST_NAME).read_text()


def _as_version_3(path: Path) -> None:
    connection = sqlite3.connect(path)
    connection.executescript(
        "BEGIN; ALTER TABLE entries DROP COLUMN viewer_json; ALTER TABLE entries DROP COLUMN reference; "
        "DELETE FROM schema_version WHERE version > 3; COMMIT;"
    )
    connection.close()


def test_a_store_from_before_viewers_renders_saying_so_and_import_migrates_it(tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    with LeaderboardStore(store) as opened:
        opened.add(fake_entry("old", 6.0, split="toy-v3-interp", **V3_TOY))
    _as_version_3(store)
    before = fingerprint_inputs([store])
    rendered = run_cli(["leaderboard", "render", "--store", store, "-o", tmp_path / "site"])
    assert rendered.exit_code == 0, rendered.output
    warning = [line for line in rendered.stderr.splitlines() if line.strip()]
    assert len(warning) == 1 and "store schema version 3, from before entries kept their frames" in warning[0]
    assert "import migrates it" in warning[0] and fingerprint_inputs([store]) == before  # render only reads
    assert "No viewer for old" in (tmp_path / "site" / "index.html").read_text()
    entry = fake_entry("new", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), reference=True, **V3_TOY)
    (tmp_path / "more").mkdir()
    (tmp_path / "more" / entry_file_name(entry)).write_text(entry_text(entry))
    assert run_cli(["leaderboard", "import", tmp_path / "more", "--store", store]).exit_code == 0
    with LeaderboardStore(store, read_only=True) as opened:
        assert opened.schema_version == 4
        assert [(found.method, found.reference, found.viewer is not None) for _, found in opened.entries()] == [
            ("old", False, False),
            ("new", True, True),
        ]


def test_every_preset_board_says_in_one_sentence_what_it_tests() -> None:
    for preset in PRESETS.values():
        names = list(preset.boards) if preset.generation >= 3 else ["official"]
        for name in names:
            found = BOARD_TESTS[(preset.name, name)]
            assert found.sentence.endswith(".") and found.sentence.count(". ") == 0
            assert found.link.startswith("../docs/presets.md#")
            heading = found.anchor.replace("-", " ")
            text = (REPOSITORY / "docs" / "presets.md").read_text().lower()
            assert any(line.lstrip("# ").replace("(", "").replace(")", "") == heading for line in text.splitlines())


def _one_board_each(reference: str = "") -> list[Entry]:
    """An entry per board, named a to h, on boards of every group; ``reference``: the method marked a reference row."""
    finger = {"dataset": "sim-finger-seed33", "version": CURRENT}
    made = [
        ("a", {"dataset": "lab", "split": "lab", "version": CURRENT, "fingerprint": "1" * 64}),
        ("b", {"dataset": "sim-toy-seed2", "split": "toy-v1-official", "version": CURRENT, "fingerprint": "2" * 64}),
        ("c", {"dataset": "sim-toy-seed22", "split": "toy-v2-official", "fingerprint": "3" * 64}),  # 1.0
        ("d", {"dataset": "sim-toy-seed22", "split": "toy-v2-official", "version": CURRENT, "fingerprint": "3" * 64}),
        ("e", {"split": "finger-v3-compose", "split_sha": "6" * 64, **finger}),
        ("f", {"split": "finger-v3-interp", "split_sha": "7" * 64, **finger}),
        ("g", {"split": "toy-v3-compose", "split_sha": "8" * 64, **V3_TOY}),
        ("h", {"dataset": "sim-toy-seed99", "split": "toy-v3-interp", "version": CURRENT}),  # not the preset's
    ]
    return [fake_entry(method, 1.0, reference=method == reference, **options) for method, options in made]


def test_boards_group_v3_bodies_first_then_v2_then_legacy_then_other() -> None:
    groups = grouped(boards(_one_board_each()))
    shown = [(group.key, [board.ranked[0].entry.method for board in group.boards]) for group in groups]
    assert shown == [
        ("toy-v3", ["g"]),
        ("finger-v3", ["f", "e"]),
        ("v2", ["d"]),
        ("legacy", ["b", "c"]),
        ("other", ["a", "h"]),
    ]


def test_show_lists_the_boards_in_the_pages_group_order_and_says_which_rows_are_reference(tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    with LeaderboardStore(store) as opened:
        opened.add_many(_one_board_each(reference="d"))
    result = run_cli(["leaderboard", "show", "--store", store])
    assert result.exit_code == 0, result.output
    rows = [line.split()[:3] for line in result.output.splitlines() if line.startswith("     1  ")]
    assert [row[1] for row in rows] == ["g", "f", "e", "d", "b", "c", "a", "h"]  # v3, v2, legacy, other
    assert [row[2] == "(reference)" for row in rows] == [method == "d" for method in "gfedbcah"]
    shown = json.loads(run_cli(["leaderboard", "show", "--store", store, "--json"]).output)
    assert [item["reference"] for item in shown].count(True) == 1  # --json keeps its own order and keys
    assert {item["entry_file"] for item in shown} == {entry_file_name(entry) for entry in _one_board_each()}


def test_the_published_leaderboard_keeps_its_budgets() -> None:
    folder = REPOSITORY / "leaderboard"
    store = (".sqlite", ".sqlite-wal", ".sqlite-shm")  # the working store is git-ignored, never published
    files = [path for path in folder.rglob("*") if path.is_file() and not path.name.endswith(store)]
    assert sum(path.stat().st_size for path in files) < SITE_BUDGET
    for path in (folder / "viewers").glob("*.js"):
        assert path.stat().st_size <= VIEWER_BUDGET, path
    for path in (folder / "entries").glob("*.json"):
        entry = read_entry_file(path)
        assert entry.viewer is None or entry.metric_version != "softprop-metrics/1.0"


def test_a_viewer_cloud_of_non_finite_points_is_refused_before_it_is_stored() -> None:
    with pytest.raises(EntryError, match="non-finite") as refused:
        viewer_data.encode_cloud([[0.0, 0.0, np.nan]], [1.0], seed=0, where="frame s09/000053, truth")
    assert str(refused.value).startswith("frame s09/000053, truth: ")
