"""Ranking: lower is better (higher for F-score), the documented tie rule, one board per dataset and split."""

from __future__ import annotations

import pytest
from leaderboard.board_builders import CURRENT, fake_entry

from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.leaderboard.ranking import boards, metric_value, rank


def _methods(entries: list, metric: str = "hausdorff_mm.mean") -> list[str]:
    return [ranked.entry.method for ranked in rank(entries, metric)]


def test_the_lowest_mean_hausdorff_ranks_first() -> None:
    entries = [fake_entry("rest", 9.0), fake_entry("deepsoro", 2.0), fake_entry("knn", 5.0)]
    ranked = rank(entries)
    assert [(item.rank, item.entry.method, item.value) for item in ranked] == [
        (1, "deepsoro", 2.0),
        (2, "knn", 5.0),
        (3, "rest", 9.0),
    ]


def test_f_score_ranks_the_highest_first() -> None:
    entries = [fake_entry("low", 1.0, fscore=0.2), fake_entry("high", 9.0, fscore=0.9)]
    assert _methods(entries, "fscore@5mm.mean") == ["high", "low"]


def test_ties_go_to_the_lower_chamfer_then_the_earlier_submission() -> None:
    entries = [
        fake_entry("late", 3.0, chamfer=1.0, submitted="2026-03-01T00:00:00Z"),
        fake_entry("worse-chamfer", 3.0 + 1e-9, chamfer=2.0),
        fake_entry("early", 3.0, chamfer=1.0, submitted="2026-01-01T00:00:00Z"),
    ]
    assert _methods(entries) == ["early", "late", "worse-chamfer"]


def test_an_entry_without_the_metric_comes_last() -> None:
    missing = fake_entry("old", 1.0)
    del missing.results["fscore@5mm"]  # type: ignore[attr-defined]
    assert _methods([missing, fake_entry("new", 5.0)], "fscore@5mm.mean") == ["new", "old"]


def test_metric_names_may_hold_dots_and_top_level_numbers_count() -> None:
    results = {"fscore@2.5mm": {"mean": 0.7}, "relative_error": 0.1}
    assert metric_value(results, "fscore@2.5mm.mean") == 0.7
    assert metric_value(results, "relative_error") == 0.1
    assert metric_value(results, "hausdorff_mm.mean") is None


def test_an_unknown_metric_is_refused_with_the_names_to_use() -> None:
    with pytest.raises(LeaderboardError, match=r"one of .*hausdorff_mm"):
        boards([fake_entry("knn", 5.0)], "hausdorf.mean")


def test_each_dataset_and_split_is_its_own_board_and_filters_pick_one() -> None:
    entries = [
        fake_entry("knn", 5.0),
        fake_entry("knn", 7.0, dataset="balloon", fingerprint="b" * 64),
        fake_entry("rest", 9.0, dataset="balloon", fingerprint="b" * 64),
    ]
    made = boards(entries)
    assert [(board.title, len(board.ranked)) for board in made] == [
        ("balloon / toy-session-0 · softprop-metrics/1.0", 2),
        ("toy / toy-session-0 · softprop-metrics/1.0", 1),
    ]
    assert [board.dataset_name for board in boards(entries, dataset="bbbb")] == ["balloon"]
    assert boards(entries, split="no-such-split") == []


def test_a_1_0_and_a_1_1_entry_never_share_a_board_and_1_1_boards_come_first() -> None:
    entries = [
        fake_entry("knn", 5.0),
        fake_entry("knn", 9.0, version=CURRENT),  # the same predictions, scored again under 1.1
        fake_entry("deepsoro", 4.0, version=CURRENT),
        fake_entry("rest", 1.0, dataset="aaa", fingerprint="a" * 64),
    ]
    made = boards(entries)
    assert [(board.metric_version, board.dataset_name) for board in made] == [
        (CURRENT, "toy"),
        ("softprop-metrics/1.0", "aaa"),
        ("softprop-metrics/1.0", "toy"),
    ]
    assert [(item.rank, item.entry.method) for item in made[0].ranked] == [(1, "deepsoro"), (2, "knn")]
    assert [(item.rank, item.entry.method) for item in made[2].ranked] == [(1, "knn")]
    assert made[2].version_label is not None and "no floor" in made[2].version_label and made[0].version_label is None


def test_a_metric_of_1_1_only_leaves_1_0_boards_unranked_saying_it_is_not_in_their_version() -> None:
    entries = [
        fake_entry("old", 5.0),
        fake_entry("new", 9.0, version=CURRENT),
        fake_entry("newer", 3.0, version=CURRENT),
    ]
    new, old = boards(entries, "hd95_mm.mean")
    assert [item.entry.method for item in new.ranked] == ["newer", "new"] and new.metric_note is None
    assert [(item.rank, item.value) for item in old.ranked] == [(None, None)]
    assert old.metric_note == "hd95_mm is not in softprop-metrics/1.0: this board is not ranked by hd95_mm.mean"
    only_old = boards([fake_entry("old", 5.0)], "visible_hd95_mm.p95")
    assert only_old[0].ranked[0].rank is None and only_old[0].metric_note is not None
    with pytest.raises(LeaderboardError, match="is in no entry"):
        boards(entries, "hd96_mm.mean")


def test_the_floor_row_is_the_earliest_entrys_never_ranked_and_absent_without_truth() -> None:
    late = fake_entry("late", 5.0, version=CURRENT, floor=1.0, board_floor=2.0, scored="2026-02-01T00:00:00Z")
    early = fake_entry("early", 7.0, version=CURRENT, floor=1.0, board_floor=1.5, scored="2026-01-01T00:00:00Z")
    (board,) = boards([late, early])
    assert board.floor_value() == 1.5 and board.floor_value("chamfer_mm.mean") == 0.15
    assert [item.entry.method for item in board.ranked] == ["late", "early"] and board.floor_note is None
    assert all(
        shown["floor"] == {"label": "floor (oracle, not ranked)", "points": 10000, "value": 1.5}
        for shown in board.to_dicts()
    )
    (plain,) = boards([fake_entry("knn", 5.0, version=CURRENT)])
    assert plain.floor is None and plain.floor_note == "no floor: the dataset carries no noiseless truth"
    (legacy,) = boards([fake_entry("knn", 5.0)])
    assert legacy.floor is None and legacy.floor_note is None  # its label already says: no floor


def _sheet_and_body(version: str) -> list:
    """A per-view sheet, good under both protocols, and a whole body, charged for its hidden side by the plain one."""
    return [
        fake_entry("sheet", 5.0, visible=5.0, version=version),
        fake_entry("body", 20.0, visible=3.0, version=version),
    ]


def test_1_1_boards_rank_by_visible_hausdorff_and_1_0_boards_by_the_plain_metric() -> None:
    current, legacy = boards([*_sheet_and_body(CURRENT), *_sheet_and_body("softprop-metrics/1.0")])
    assert (current.metric_version, current.metric) == (CURRENT, "visible_hausdorff_mm.mean")
    assert [(item.rank, item.entry.method, item.value) for item in current.ranked] == [
        (1, "body", 3.0),
        (2, "sheet", 5.0),
    ]
    assert (legacy.metric_version, legacy.metric) == ("softprop-metrics/1.0", "hausdorff_mm.mean")
    assert [(item.rank, item.entry.method, item.value) for item in legacy.ranked] == [
        (1, "sheet", 5.0),
        (2, "body", 20.0),
    ]
    assert [shown["metric"] for shown in current.to_dicts()] == ["visible_hausdorff_mm.mean"] * 2
    assert [item.entry.method for item in rank(_sheet_and_body(CURRENT))] == ["body", "sheet"]  # rank alone agrees
    assert [item.entry.method for item in rank(_sheet_and_body("softprop-metrics/1.0"))] == ["sheet", "body"]


def test_a_metric_given_ranks_every_board_by_it() -> None:
    made = boards([*_sheet_and_body(CURRENT), *_sheet_and_body("softprop-metrics/1.0")], "hausdorff_mm.mean")
    assert [[item.entry.method for item in board.ranked] for board in made] == [["sheet", "body"]] * 2
    made = boards([*_sheet_and_body(CURRENT), *_sheet_and_body("softprop-metrics/1.0")], "visible_hausdorff_mm.mean")
    assert [[item.entry.method for item in board.ranked] for board in made] == [["body", "sheet"]] * 2
