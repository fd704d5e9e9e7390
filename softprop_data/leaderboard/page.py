"""``index.html``: the boards in their groups, each with what it tests, its ranking, chart, viewers and breakdowns.

The page opens with two sentences (``words.INTRO``), then a tab per board, grouped (``groups.grouped``):
one group per v3 body, then v2, then ``legacy`` folded under one heading, then ``other``; the first
tab, a current board where there is one, is shown first. Reference rows carry a "reference" badge;
the floor row sits in the table's footer, outside the ranking. The details follow the boards
(``words.ABOUT``). Everything is inline but the viewers' data files (``viewers``), loaded by
``<script src>``; every string a submitter chose is escaped.
"""

from __future__ import annotations

from collections.abc import Sequence

from softprop_data.leaderboard.chart import breakdowns, chart
from softprop_data.leaderboard.columns import (
    Column,
    chart_family,
    columns,
    direction,
    fingerprints,
    floor_value,
    h,
    notes,
    number,
    rank_text,
    value,
)
from softprop_data.leaderboard.groups import Group, board_preset, board_test, grouped
from softprop_data.leaderboard.page_assets import SCRIPT, STYLE
from softprop_data.leaderboard.published import VIEWERS
from softprop_data.leaderboard.ranking import Board
from softprop_data.leaderboard.versions import FLOOR_LABEL
from softprop_data.leaderboard.viewers import viewer_id, viewers_html
from softprop_data.leaderboard.words import ABOUT, GROUP_NOTES, INTRO

__all__ = ["render_html"]

_BADGE = '<span class="badge">reference</span>'


def _header_cell(label: str, numeric: bool, sort: str | None = None) -> str:
    kind = ' data-type="number"' if numeric else ' class="text"'
    sorted_by = f' aria-sort="{sort}"' if sort else ""
    return f'<th scope="col"{kind}{sorted_by}><button type="button">{h(label)}</button></th>'


def _floor_row(board: Board, shown: Sequence[Column]) -> str:
    """The floor as a footer row: outside the ranked rows, so sorting never moves it among them."""
    if board.floor is None:
        return ""
    cells = ['<td data-value="">—</td>', f'<td class="text">{h(FLOOR_LABEL)}{_BADGE}</td>', '<td class="text">—</td>']
    cells += [f"<td>{number(floor_value(board, column), column.digits)}</td>" for column in shown]
    return f'<tfoot><tr class="floor reference">{"".join(cells)}</tr></tfoot>'


def _ranking_table(board: Board, index: int) -> str:
    shown = columns(board)
    headers = [
        _header_cell("Rank", True, "ascending"),
        _header_cell("Method", False),
        _header_cell("Authors", False),
        *(_header_cell(column.label, True) for column in shown),
    ]
    rows = []
    for ranked in board.ranked:
        entry = ranked.entry
        badge = _BADGE if entry.reference else ""
        cells = [
            f'<td data-value="{"" if ranked.rank is None else ranked.rank}">{rank_text(ranked)}</td>',
            f'<td class="text method" data-value="{h(entry.method)}">{h(entry.method)}{badge}</td>',
            f'<td class="text" data-value="{h(entry.authors)}">{h(entry.authors)}</td>',
        ]
        for column in shown:
            found = value(entry, column)
            raw = "" if found is None else repr(found)
            cells.append(f'<td data-value="{raw}">{number(found, column.digits)}</td>')
        kind = "entry reference" if entry.reference else "entry"
        rows.append(f'<tr class="{kind}">{"".join(cells)}</tr>')
    return (
        f'<div class="wide"><table class="ranking" id="ranking-{index}"><thead><tr>{"".join(headers)}</tr></thead>'
        f"<tbody>{''.join(rows)}</tbody>{_floor_row(board, shown)}</table></div>"
    )


def _tests(board: Board) -> str:
    found = board_test(board)
    if found is None:
        return ""
    return (
        f'<p class="tests"><strong>What it tests:</strong> {h(found.sentence)} '
        f'(<a href="{h(found.link)}">docs/presets.md</a>)</p>'
    )


def _section(board: Board, index: int, group: Group) -> str:
    shown_notes = "".join(f'<p class="note">{h(note)}</p>' for note in notes(board))
    floor = " The dashed green line is the floor (oracle, not ranked)." if board.floor is not None else ""
    label = chart_family(board)[1]
    return (
        f'<section class="board" id="board-{index}" data-board="{index}" data-group="{h(group.key)}" '
        f'aria-label="{h(board.title)}"><h2>{h(board.title)}</h2>{_tests(board)}'
        f'<p class="meta">dataset fingerprint <code>{h(board.dataset_fingerprint)}</code>, split sha256 '
        f"<code>{h(board.split_sha256)}</code>{fingerprints(board, ('<code>', '</code>'))}; "
        f"ranked by <code>{h(board.metric)}</code> "
        f"({direction(board.metric)}); click a column header to sort.</p>{shown_notes}"
        f"{_ranking_table(board, index)}<figure>{chart(board)}<figcaption>Mean {label} per method "
        f"(bars), median (circles) and p95 (red ticks).{floor}</figcaption></figure>"
        f"{viewers_html(board)}{breakdowns(board)}</section>"
    )


def _tab_label(board: Board, group: Group) -> str:
    found = board_preset(board)
    if found is None or group.legacy:
        return board.title
    label = found[1] if group.current else found[0].name
    return label + ("" if board.part == "test" else f" ({board.part})")


def _nav(groups: Sequence[Group], indexes: dict[int, int]) -> str:
    parts = []
    for group in groups:
        buttons = "".join(
            f'<button type="button" role="tab" data-board="{indexes[id(board)]}" title="{h(board.title)}">'
            f"{h(_tab_label(board, group))}</button>"
            for board in group.boards
        )
        if group.legacy:
            count = f"{len(group.boards)} board{'s' if len(group.boards) != 1 else ''}"
            parts.append(
                f'<details class="group" data-group="legacy"><summary>legacy: v1 and softprop-metrics/1.0 '
                f'({count})</summary><div class="folded">{buttons}</div></details>'
            )
        else:
            parts.append(
                f'<div class="group" data-group="{h(group.key)}"><span class="group-name">{h(group.key)}</span>'
                f"{buttons}</div>"
            )
    return f'<nav class="tabs" role="tablist">{"".join(parts)}</nav>'


def _group_notes(groups: Sequence[Group]) -> str:
    found = [
        f"<strong>{h(group.key)}</strong>: {h(GROUP_NOTES[group.key])}" for group in groups if group.key in GROUP_NOTES
    ]
    return f'<p class="meta">{" ".join(found)}</p>' if found else ""


def render_html(made: Sequence[Board]) -> str:
    """The page of ``made`` (the boards, any order: the page groups and orders them)."""
    groups = grouped(made)
    ordered = [(board, group) for group in groups for board in group.boards]
    indexes = {id(board): index for index, (board, _) in enumerate(ordered)}
    sections = "".join(_section(board, index, group) for index, (board, group) in enumerate(ordered))
    empty = "" if made else "<p>No entries yet: add one with <code>softprop-data leaderboard submit</code>.</p>"
    data = "".join(
        f'<script src="{VIEWERS}/{h(viewer_id(ranked.entry))}.js"></script>'
        for board, _ in ordered
        for ranked in board.ranked
        if ranked.entry.viewer is not None
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>softprop-data leaderboard</title><style>{STYLE}</style></head><body>"
        f'<h1>softprop-data leaderboard</h1><p class="intro">{h(INTRO).replace("`", "")}</p>'
        f"{_nav(groups, indexes)}{empty}{sections}"
        f'<section class="about"><h2>How the numbers are made</h2>{_group_notes(groups)}'
        f"<p>{h(ABOUT).replace('`', '')}</p></section>"
        f"{data}<script>{SCRIPT}</script></body></html>\n"
    )
