"""leaderboard submit/show/render/import: re-scored rows, duplicates once, escaped pages, 8 writers at once."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner, Result
from leaderboard.board_builders import CURRENT, V3_TOY, Scene, fake_entry, fake_viewer, make_scene, write_submission

from softprop_data.cli import main
from softprop_data.leaderboard.entries import entry_file_name, entry_text
from softprop_data.leaderboard.public import export_public
from softprop_data.leaderboard.render import write_board
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.leaderboard.viewer_data import viewer_json
from softprop_data.metrics import METRIC_VERSION

SCRIPT = "<script>alert(1)</script>"


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("board"))


def _submit(scene: Scene, store: Path, submission: Path, method: str, *extra: str) -> Result:
    arguments = ["leaderboard", "submit", str(scene.dataset), "--split", str(scene.split)]
    arguments += ["--submission", str(submission), "--method", method, "--store", str(store), *extra]
    return CliRunner().invoke(main, arguments)


def test_submit_scores_the_predictions_and_stores_the_provenance(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    result = _submit(scene, store, write_submission(scene, tmp_path / "p.h5", 2.0), "shift2", "--json")
    assert result.exit_code == 0, result.output
    shown = json.loads(result.output)
    assert not shown["duplicate"] and shown["method"] == "shift2"
    assert 1.0 < shown["results"]["hausdorff_mm"]["median"] <= 2.0 + 1e-4
    assert shown["split_sha256"] == scene.split_sha and shown["metric_version"] == METRIC_VERSION
    assert shown["version"] == "1.2.0" and shown["scoring_fingerprint"] == shown["results"]["scoring_fingerprint"]
    assert shown["reference"] is False  # only --reference makes a reference row
    assert [frame["pick"] for frame in shown["viewer"]["frames"]] == ["worst", "worst", "worst", "median"]
    assert shown["board_floor"] is None and shown["results"]["floor"] is None  # the scene carries no truth
    assert shown["dataset_name"] == "sim-balloon-seed1" and len(shown["dataset_fingerprint"]) == 64
    assert shown["runtime_ms_per_frame"] == 1.5 and shown["hardware"] == "cpu"
    assert set(shown["results"]["by_session"]["hausdorff_mm"]) and shown["package_version"]


def test_submit_json_prints_the_entry_with_a_summary_of_its_viewer_not_its_clouds(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    result = _submit(scene, store, write_submission(scene, tmp_path / "p.h5", 2.0), "m", "--json")
    assert result.exit_code == 0, result.output
    shown = json.loads(result.output)
    with LeaderboardStore(store, read_only=True) as opened:
        ((_, stored),) = opened.entries()
    assert stored.viewer is not None and shown["results"] == stored.results  # the entry, its results whole
    viewer, frames = shown["viewer"], stored.viewer["frames"]
    assert len(json.dumps(viewer)) < 3_000 and '"xyz"' not in result.output  # the clouds take 130 kB at full size
    text = viewer_json(stored.viewer).encode()
    assert viewer["bytes"] == len(text) and viewer["sha256"] == hashlib.sha256(text).hexdigest()
    assert len(result.output) < len(entry_text(stored)) - viewer["bytes"] + 3_000  # all of it but the clouds
    assert [frame["frame_uid"] for frame in viewer["frames"]] == [frame["frame_uid"] for frame in frames]
    for summary, frame in zip(viewer["frames"], frames, strict=True):
        assert summary["points"] == frame["points"] and "truth" not in summary
        assert summary["stored_points"] == {side: frame[side]["count"] for side in ("truth", "prediction")}


def test_a_duplicate_submission_is_reported_and_not_counted_twice(scene: Scene, tmp_path: Path) -> None:
    store, submission = tmp_path / "lb.sqlite", write_submission(scene, tmp_path / "p.h5", 1.0)
    first = _submit(scene, store, submission, "first")
    assert first.exit_code == 0 and "visible_hausdorff_mm.mean" in first.output  # what the 1.1 board ranks by
    again = _submit(scene, store, submission, "second")
    assert again.exit_code == 0 and "already on the board" in again.output and "not counted twice" in again.output
    with LeaderboardStore(store) as opened:
        assert [entry.method for _, entry in opened.entries()] == ["first"]


def test_a_results_file_is_not_accepted_as_a_submission(scene: Scene, tmp_path: Path) -> None:
    claimed = tmp_path / "results.json"
    claimed.write_text(json.dumps({"hausdorff_mm": {"mean": 0.0}}))
    result = _submit(scene, tmp_path / "lb.sqlite", claimed, "cheat")
    assert result.exit_code == 1 and "not an HDF5 file" in result.output
    assert not (tmp_path / "lb.sqlite").exists()  # a refused submission leaves no new store behind


def test_submit_with_hidden_labels_scores_and_keeps_the_frames_like_the_full_file(scene: Scene, tmp_path: Path) -> None:
    public, labels = tmp_path / "public.h5", tmp_path / "labels.h5"
    export_public(scene.dataset, scene.split, public, labels)
    submission = write_submission(scene, tmp_path / "p.h5", 2.0)
    full = _submit(scene, tmp_path / "full.sqlite", submission, "m", "--json")
    arguments = ["leaderboard", "submit", str(public), "--split", str(scene.split), "--submission", str(submission)]
    hidden = CliRunner().invoke(
        main, [*arguments, "--method", "m", "--labels", str(labels), "--store", str(tmp_path / "h.sqlite"), "--json"]
    )
    assert hidden.exit_code == 0, hidden.output
    assert json.loads(hidden.output)["results"] == json.loads(full.output)["results"]
    assert json.loads(hidden.output)["viewer"] == json.loads(full.output)["viewer"]  # the hidden clouds, as scored


def test_show_ranks_best_first_and_json_lists_methods_with_scores(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    for shift in (3.0, 1.0, 2.0):
        assert _submit(scene, store, write_submission(scene, tmp_path / f"p{shift}.h5", shift), f"shift{shift:g}")
    result = CliRunner().invoke(
        main, ["leaderboard", "show", "--store", str(store), "--json", "--dataset", "sim-balloon-seed1"]
    )
    assert result.exit_code == 0, result.output
    shown = json.loads(result.output)
    assert [item["method"] for item in shown] == ["shift1", "shift2", "shift3"]
    assert [item["rank"] for item in shown] == [1, 2, 3] and "chamfer_mm" in shown[0]["scores"]
    by_fscore = CliRunner().invoke(main, ["leaderboard", "show", "--store", str(store), "--metric", "fscore@5mm.mean"])
    assert by_fscore.exit_code == 0 and by_fscore.output.index("shift1") < by_fscore.output.index("shift3")


def test_render_writes_the_pages_and_import_rebuilds_the_same_store(tmp_path: Path) -> None:
    entries = [fake_entry("knn", 5.0), fake_entry("rest", 9.0), fake_entry(SCRIPT, 7.0, description=SCRIPT)]
    store = tmp_path / "lb.sqlite"
    with LeaderboardStore(store) as opened:
        opened.add_many(entries)
    output = tmp_path / "site"
    result = CliRunner().invoke(main, ["leaderboard", "render", "-o", str(output), "--store", str(store)])
    assert result.exit_code == 0, result.output
    assert len(list((output / "entries").glob("*.json"))) == 3
    readme = (output / "README.md").read_text()
    assert "| 1 | knn |" in readme and readme.index("knn") < readme.index("rest")
    rebuilt = tmp_path / "rebuilt.sqlite"
    imported = CliRunner().invoke(
        main, ["leaderboard", "import", str(output / "entries"), "--store", str(rebuilt), "--json"]
    )
    assert imported.exit_code == 0 and json.loads(imported.output)["added"] == 3
    with LeaderboardStore(store) as first, LeaderboardStore(rebuilt) as second:
        assert sorted(e.to_dict().items().__repr__() for _, e in first.entries()) == sorted(
            e.to_dict().items().__repr__() for _, e in second.entries()
        )
    again = CliRunner().invoke(main, ["leaderboard", "import", str(output / "entries"), "--store", str(rebuilt)])
    assert again.exit_code == 0 and "0 entries added" in again.output and "3 already there" in again.output


def test_every_user_string_is_escaped_in_the_page_and_the_markdown(tmp_path: Path) -> None:
    entry = fake_entry(SCRIPT, 7.0, description=f"{SCRIPT} & | pipes", sha="a" * 64)
    write_board([entry, fake_entry("knn", 5.0)], tmp_path)
    page = (tmp_path / "index.html").read_text()
    assert SCRIPT not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert page.count("<script>") == 1  # the page's own, and nothing a submitter wrote
    readme = (tmp_path / "README.md").read_text()
    assert SCRIPT not in readme and "&lt;script&gt;" in readme


def test_the_page_needs_nothing_from_outside_its_folder(tmp_path: Path) -> None:
    viewer = fake_entry("mine", 5.0, split="toy-v3-interp", viewer=fake_viewer(10.0), **V3_TOY)
    write_board([fake_entry("knn", 5.0), viewer], tmp_path)
    page = (tmp_path / "index.html").read_text()
    assert "http" not in page and "<link" not in page and "<svg" in page and "fetch(" not in page
    sources = re.findall(r'src="([^"]*)"', page)  # only the viewers' data files beside it, by <script src>
    assert sources == [f"viewers/{entry_file_name(viewer).removesuffix('.json')}.js"]
    assert all((tmp_path / source).is_file() for source in sources)


def test_rendering_an_unchanged_store_changes_no_file(tmp_path: Path) -> None:
    entries = [fake_entry("knn", 5.0), fake_entry("rest", 9.0)]
    write_board(entries, tmp_path)
    before = {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()}
    write_board(entries, tmp_path)
    assert {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()} == before


@pytest.mark.slow
def test_eight_concurrent_submit_processes_all_land_without_a_lock_error(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "shared" / "lb.sqlite"
    script = Path(sys.executable).with_name("softprop-data")  # the installed command, as users run it
    program = [str(script)] if script.is_file() else [sys.executable, "-m", "softprop_data.cli"]
    command = [*program, "leaderboard", "submit", str(scene.dataset)]
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    processes = [
        subprocess.Popen(
            [
                *command,
                "--split",
                str(scene.split),
                "--submission",
                str(write_submission(scene, tmp_path / f"p{index}.h5", 0.5 * index)),
                "--method",
                f"m{index}",
                "--store",
                str(store),
                "--workers",
                "1",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=environment,
        )
        for index in range(8)
    ]
    outcomes = [(process.wait(timeout=240), *process.communicate()) for process in processes]
    for code, out, err in outcomes:
        assert code == 0, out + err
        assert "locked" not in err and "Traceback" not in err
    with LeaderboardStore(store) as opened:
        assert sorted(entry.method for _, entry in opened.entries()) == [f"m{index}" for index in range(8)]


def test_render_and_show_rank_1_1_boards_by_visible_hausdorff_and_1_0_boards_by_plain(tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    with LeaderboardStore(store) as opened:  # a sheet and a whole body whose order the two metrics reverse
        for version in (CURRENT, "softprop-metrics/1.0"):
            opened.add_many(
                [
                    fake_entry("sheet", 5.0, visible=5.0, version=version, sha=f"{version[-1]}1".ljust(64, "0")),
                    fake_entry("body", 20.0, visible=3.0, version=version, sha=f"{version[-1]}2".ljust(64, "0")),
                ]
            )
    rendered = CliRunner().invoke(main, ["leaderboard", "render", "-o", str(tmp_path / "site"), "--store", str(store)])
    assert rendered.exit_code == 0, rendered.output
    boards = (tmp_path / "site" / "README.md").read_text().split("\n### ")[1:]
    legacy, current = (next(board for board in boards if version in board.split("\n")[0]) for version in ("1.0", "1.1"))
    assert "ranked by `visible_hausdorff_mm.mean`" in current and current.index("| 1 | body |") < current.index("sheet")
    assert "ranked by `hausdorff_mm.mean`" in legacy and legacy.index("| 1 | sheet |") < legacy.index("body")
    assert "| Visible Hausdorff mean (mm) | Hausdorff mean (mm) |" in current  # the ranking column first
    shown = CliRunner().invoke(main, ["leaderboard", "show", "--store", str(store), "--json"])
    assert [(item["method"], item["metric"]) for item in json.loads(shown.output)] == [
        ("body", "visible_hausdorff_mm.mean"),
        ("sheet", "visible_hausdorff_mm.mean"),
        ("sheet", "hausdorff_mm.mean"),
        ("body", "hausdorff_mm.mean"),
    ]
    told = ["leaderboard", "show", "--store", str(store), "--json", "--metric", "hausdorff_mm.mean"]
    assert [item["method"] for item in json.loads(CliRunner().invoke(main, told).output)] == ["sheet", "body"] * 2
