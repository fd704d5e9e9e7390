"""``leaderboard render``: README.md, index.html, one entries/*.json per entry and the viewers' data files.

Both pages open with two sentences (what is measured, how to submit: ``words.INTRO``) and show the
boards in their groups (``groups``): the v3 bodies first, each with its interp and compose boards,
then v2, then legacy (v1 and every softprop-metrics/1.0 board), then other; each preset's board says
in one sentence what it tests. The details follow the boards. Reference rows are marked; a board's
floor row ("floor (oracle, not ranked)") sits below its entries, outside the ranking, or the board
says why it has none. The page (``page``) needs nothing from outside the folder: inline CSS and
script, inline SVG charts, and each entry's viewer data in ``viewers/<entry>.js`` (``viewers``),
loaded by ``<script src>`` so that it works from file://. Every string a submitter chose is escaped.
The output is a function of the entries alone, with no timestamp, so re-rendering an unchanged
store changes no file. Each file is written under a temporary name and renamed into place, and
``.softprop-render.json`` lists them; a folder holding files render did not write is refused
(``published``). Everything is made before anything is written: one entry's viewer over its budget,
or the folder over ``SITE_BUDGET``, is refused with nothing written.
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from pathlib import Path

from softprop_data._atomic import output_error
from softprop_data.leaderboard.columns import (
    columns,
    direction,
    fingerprints,
    floor_value,
    notes,
    number,
    rank_text,
    value,
)
from softprop_data.leaderboard.entries import Entry, entry_file_name, entry_text
from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.leaderboard.groups import board_test, grouped
from softprop_data.leaderboard.page import render_html
from softprop_data.leaderboard.published import (
    ENTRIES,
    MANIFEST_NAME,
    PAGES,
    VIEWERS,
    claim_folder,
    write_folder,
    write_manifest,
    write_page,
)
from softprop_data.leaderboard.ranking import Board, boards
from softprop_data.leaderboard.versions import FLOOR_LABEL
from softprop_data.leaderboard.viewer_data import SITE_BUDGET
from softprop_data.leaderboard.viewers import NO_VIEWER, viewer_file
from softprop_data.leaderboard.words import ABOUT, GROUP_NOTES, INTRO

__all__ = ["INTRO", "render_html", "render_markdown", "write_board"]

_STORE_SUFFIXES = (".sqlite", ".sqlite-wal", ".sqlite-shm")  # the working store is git-ignored, never published

# -- Markdown ------------------------------------------------------------------------------

_MARKDOWN_SPECIAL = str.maketrans({char: "\\" + char for char in "\\`*_[]|#"})


def _md(text: str) -> str:
    """Text that Markdown shows as it is: no HTML, no table break, no emphasis or link."""
    return html.escape(" ".join(text.split()), quote=False).translate(_MARKDOWN_SPECIAL)


def _markdown_board(board: Board) -> list[str]:
    shown = columns(board)
    found = board_test(board)
    tests = [f"What it tests: {found.sentence} ([docs/presets.md]({found.link}))", ""] if found else []
    lines = [
        f"### {_md(board.title)}",
        "",
        *tests,
        f"Dataset `{board.dataset_fingerprint[:16]}…`, split sha256 `{board.split_sha256[:16]}…`"
        f"{fingerprints(board, ('`', '`'))}, ranked by `{board.metric}` ({direction(board.metric)}).",
        "",
        *(f"**{_md(note)}**\n" for note in notes(board)),
        "| rank | method | authors | " + " | ".join(column.label for column in shown) + " | metric version |",
        "|---:|---|---|" + "---:|" * len(shown) + "---|",
    ]
    for ranked in board.ranked:
        entry = ranked.entry
        cells = [number(value(entry, column), column.digits) for column in shown]
        method = _md(entry.method) + (" (reference)" if entry.reference else "")
        lines.append(
            f"| {rank_text(ranked)} | {method} | {_md(entry.authors) or '—'} | "
            + " | ".join(cells)
            + f" | {_md(entry.metric_version)} |"
        )
    if board.floor is not None:
        cells = [number(floor_value(board, column), column.digits) for column in shown]
        lines.append(f"| — | *{FLOOR_LABEL}* | — | " + " | ".join(cells) + f" | {_md(board.metric_version)} |")
    return [*lines, "", *_viewer_lines(board)]


def _viewer_lines(board: Board) -> list[str]:
    """Where the board's viewers are, and which entries have none (1.0 boards have none to speak of)."""
    if board.legacy:
        return []
    lines = []
    if any(ranked.entry.viewer is not None for ranked in board.ranked):
        lines += ["Each entry's three worst test frames and its median one, in 3-D: open `index.html`.", ""]
    without = [_md(ranked.entry.method) for ranked in board.ranked if ranked.entry.viewer is None]
    if without:
        lines += [f"No viewer for {', '.join(without)}: {NO_VIEWER}.", ""]
    return lines


def render_markdown(made: Sequence[Board]) -> str:
    lines = ["# softprop-data leaderboard", "", INTRO, ""]
    if not made:
        lines += ["No entries yet: add one with `softprop-data leaderboard submit`.", ""]
    for group in grouped(made):
        lines += [f"## {group.key}", ""]
        if group.key in GROUP_NOTES:
            lines += [GROUP_NOTES[group.key], ""]
        for board in group.boards:
            lines += _markdown_board(board)
    lines += ["## How the numbers are made", "", ABOUT, ""]
    return "\n".join(lines)


# -- files ----------------------------------------------------------------------------------


def _unowned_bytes(folder: Path) -> int:
    """The bytes of the folder's files that render does not write (presets/, reference/...), the store aside."""
    if not folder.is_dir():
        return 0
    owned = {folder / name for name in (*PAGES, MANIFEST_NAME, ENTRIES, VIEWERS)}
    total = 0
    for path in folder.rglob("*"):
        if any(parent in owned for parent in (path, *path.parents)) or path.name.endswith(_STORE_SUFFIXES):
            continue
        if path.is_file() and not path.is_symlink():
            total += path.stat().st_size
    return total


def _check_budget(folder: Path, texts: Sequence[str]) -> None:
    made = sum(len(text.encode("utf-8")) for text in texts)
    total = made + _unowned_bytes(folder)
    if total > SITE_BUDGET:
        raise LeaderboardError(
            f"{folder}: the published folder would take {total:,} bytes ({made:,} of them render's), over the "
            f"budget of {SITE_BUDGET:,}; nothing was written: leave out entries or lower viewer_data.MAX_POINTS"
        )


def write_board(
    entries: Sequence[Entry], output: str | os.PathLike[str], metric: str | None = None, *, overwrite: bool = False
) -> list[Path]:
    """Write README.md, index.html, entries/*.json and viewers/*.js into ``output``, listed in its render manifest.

    Each board ranks by ``metric``, or where it is None by its version's (``ranking.default_metric``).

    A file there that render did not write is refused (``OutputExistsError``) unless ``overwrite``
    (``softprop_data.leaderboard.published``); other siblings are left alone. Returns the paths
    written, the manifest aside.
    """
    folder = Path(output)
    claim_folder(folder, overwrite)
    made = boards(entries, metric)
    readme, page = render_markdown(made), render_html(made)
    entry_files = {entry_file_name(entry): entry_text(entry) for entry in entries}
    viewer_files = dict(viewer_file(entry) for entry in entries if entry.viewer is not None)
    _check_budget(folder, [readme, page, *entry_files.values(), *viewer_files.values()])
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise output_error(folder, error) from None
    pages = [folder / "README.md", folder / "index.html"]
    write_page(pages[0], readme)
    write_page(pages[1], page)
    viewers = {name.removeprefix(f"{VIEWERS}/"): text for name, text in viewer_files.items()}
    written = [*pages, *write_folder(folder / ENTRIES, entry_files), *write_folder(folder / VIEWERS, viewers)]
    write_manifest(folder, written)
    return written
