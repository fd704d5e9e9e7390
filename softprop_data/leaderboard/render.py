"""``leaderboard render``: README.md, a self-contained index.html and one entries/*.json per entry.

The page needs nothing from outside it (no CDN, no image file): inline CSS, a few lines of
script for the tabs and the sortable columns, and inline SVG bar charts. Boards come newest
metric version first; a 1.0 board is labelled (``versions.LEGACY_LABEL``); a board's floor row
("floor (oracle, not ranked)") sits below its entries, outside the ranking (the page's ``tfoot``,
which sorting leaves alone), or the board says why it has none. Every string a submitter
chose (method, authors, description, hardware) is escaped, in the page and in the Markdown.
The output is a function of the entries alone, with no timestamp, so re-rendering an unchanged
store changes no file. Each file is written under a temporary name and renamed into place, and
``.softprop-render.json`` lists them; a folder holding files render did not write is refused
(``softprop_data.leaderboard.published``).
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from softprop_data._atomic import output_error
from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.published import ENTRIES, claim_folder, write_entries, write_manifest, write_page
from softprop_data.leaderboard.ranking import Board, Ranked, boards, default_metric, higher_is_better, metric_value
from softprop_data.leaderboard.versions import FLOOR_LABEL

__all__ = ["INTRO", "render_html", "render_markdown", "write_board"]

INTRO = (
    "The published softprop-data leaderboard. Every number here was recomputed by "
    "`softprop-data leaderboard submit` from the submitted predictions, against test labels kept private; "
    "none is taken from the submitter (runtime and hardware are as reported). Each entry carries its "
    "dataset fingerprint, split sha256, metric version and package version. `entries/*.json` holds one "
    "reviewable file per entry (`softprop-data leaderboard import entries/` rebuilds the store from them), "
    "`index.html` shows the same boards as one self-contained page, and "
    "`softprop-data leaderboard render -o leaderboard/` regenerates all three; the working store, "
    "`leaderboard.sqlite`, stays out of git. Boards never mix metric versions (the newest come first, "
    "softprop-metrics/1.0 boards are labelled as such); where the dataset carries noiseless truth, each board "
    "shows its noise floor, the oracle at 10,000 points, as a row that is never ranked. "
    "Ranking and ties: docs/leaderboard.md."
)


@dataclass(frozen=True)
class _Column:
    label: str
    metric: str | None  # None: a text column
    digits: int = 3


_COLUMNS = (
    _Column("Hausdorff mean (mm)", "hausdorff_mm.mean"),
    _Column("Hausdorff median (mm)", "hausdorff_mm.median"),
    _Column("Hausdorff p95 (mm)", "hausdorff_mm.p95"),
    _Column("Chamfer mean (mm)", "chamfer_mm.mean"),
    _Column("F-score@5mm", "fscore@5mm.mean"),
    _Column("Visible Hausdorff mean (mm)", "visible_hausdorff_mm.mean"),
    _Column("Runtime (ms/frame)", "runtime", 2),
)
_HD95 = _Column("HD95 mean (mm)", "hd95_mm.mean")  # softprop-metrics/1.1 on
_SESSION_METRICS = (
    ("Hausdorff mean (mm)", "hausdorff_mm", "mean"),
    ("Hausdorff median (mm)", "hausdorff_mm", "median"),
    ("Hausdorff p95 (mm)", "hausdorff_mm", "p95"),
    ("Chamfer mean (mm)", "chamfer_mm", "mean"),
    ("F-score@5mm", "fscore@5mm", "mean"),
    ("Visible Hausdorff mean (mm)", "visible_hausdorff_mm", "mean"),
)


def _columns(board: Board) -> list[_Column]:
    """The board's columns, the one it ranks by first."""
    columns = list(_COLUMNS)
    if not board.legacy:
        columns.insert(columns.index(_COLUMNS[3]), _HD95)
    ranking = next((column for column in columns if column.metric == board.metric), None)
    if ranking is not None:
        columns.remove(ranking)
    return [ranking or _Column(board.metric, board.metric), *columns]


def _chart_family(board: Board) -> tuple[str, str]:
    """The Hausdorff the chart draws, and its label: the board's ranking one, or its version's default's."""
    name = board.metric.split(".")[0]
    if name not in ("hausdorff_mm", "visible_hausdorff_mm"):
        name = default_metric(board.metric_version).split(".")[0]
    return name, "visible Hausdorff" if name.startswith("visible_") else "Hausdorff"


def _value(entry: Entry, column: _Column) -> float | None:
    if column.metric == "runtime":
        return entry.runtime_ms_per_frame
    return None if column.metric is None else metric_value(entry.results, column.metric)


def _floor_value(board: Board, column: _Column) -> float | None:
    return None if column.metric in (None, "runtime") else board.floor_value(column.metric)


def _rank(ranked: Ranked) -> str:
    return "—" if ranked.rank is None else str(ranked.rank)


def _notes(board: Board) -> list[str]:
    """What the reader must know about the board's numbers: its version's label, no metric, no floor."""
    return [note for note in (board.version_label, board.metric_note, board.floor_note) if note]


def _fingerprints(board: Board, code: tuple[str, str] = ("", "")) -> str:
    """The board's scoring fingerprint (schema-checked hex), or that its entries read different data."""
    found = [f"{code[0]}{sha[:16]}…{code[1]}" for sha in board.scoring_fingerprints]
    if len(found) > 1:
        return f", scoring fingerprints differ ({', '.join(found)}): its entries were scored on different data"
    return f", scoring fingerprint {found[0]}" if found else ""


def _number(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _direction(metric: str) -> str:
    return "higher is better" if higher_is_better(metric) else "lower is better"


# -- Markdown ------------------------------------------------------------------------------

_MARKDOWN_SPECIAL = str.maketrans({char: "\\" + char for char in "\\`*_[]|#"})


def _md(text: str) -> str:
    """Text that Markdown shows as it is: no HTML, no table break, no emphasis or link."""
    return html.escape(" ".join(text.split()), quote=False).translate(_MARKDOWN_SPECIAL)


def _markdown_board(board: Board) -> list[str]:
    columns = _columns(board)
    lines = [
        f"## {_md(board.title)}",
        "",
        f"Dataset `{board.dataset_fingerprint[:16]}…`, split sha256 `{board.split_sha256[:16]}…`"
        f"{_fingerprints(board, ('`', '`'))}, ranked by `{board.metric}` ({_direction(board.metric)}).",
        "",
        *(f"**{_md(note)}**\n" for note in _notes(board)),
        "| rank | method | authors | " + " | ".join(column.label for column in columns) + " | metric version |",
        "|---:|---|---|" + "---:|" * len(columns) + "---|",
    ]
    for ranked in board.ranked:
        entry = ranked.entry
        cells = [_number(_value(entry, column), column.digits) for column in columns]
        lines.append(
            f"| {_rank(ranked)} | {_md(entry.method)} | {_md(entry.authors) or '—'} | "
            + " | ".join(cells)
            + f" | {_md(entry.metric_version)} |"
        )
    if board.floor is not None:
        cells = [_number(_floor_value(board, column), column.digits) for column in columns]
        lines.append(f"| — | *{FLOOR_LABEL}* | — | " + " | ".join(cells) + f" | {_md(board.metric_version)} |")
    return [*lines, ""]


def render_markdown(made: Sequence[Board]) -> str:
    lines = ["# softprop-data leaderboard", "", INTRO, ""]
    if not made:
        lines += ["No entries yet: add one with `softprop-data leaderboard submit`.", ""]
    for board in made:
        lines += _markdown_board(board)
    return "\n".join(lines)


# -- HTML ----------------------------------------------------------------------------------


def _h(text: object) -> str:
    return html.escape(str(text), quote=True)


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2rem auto; max-width: 72rem; padding: 0 1rem; color: #222; }
p.intro, p.meta { color: #555; max-width: 60rem; }
nav.tabs { display: flex; flex-wrap: wrap; gap: .25rem; border-bottom: 2px solid #4477aa; margin: 1.5rem 0 1rem; }
nav.tabs button { border: 1px solid #ccc; border-bottom: none; background: #f3f3f3; padding: .4rem .8rem;
  cursor: pointer; font: inherit; }
nav.tabs button[aria-selected="true"] { background: #4477aa; color: #fff; border-color: #4477aa; }
table { border-collapse: collapse; margin: .5rem 0 1rem; }
th, td { padding: .3rem .6rem; border-bottom: 1px solid #ddd; text-align: right; }
th.text, td.text { text-align: left; }
th button { border: none; background: none; font: inherit; font-weight: bold; cursor: pointer; padding: 0; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
tbody tr:nth-child(odd) { background: #f7f9fc; }
svg.chart text { font-size: 12px; fill: #333; }
svg.chart rect.bar { fill: #4477aa; }
svg.chart circle.median { fill: #fff; stroke: #222; stroke-width: 1.5; }
svg.chart line.p95 { stroke: #cc3311; stroke-width: 3; }
svg.chart line.axis { stroke: #999; }
svg.chart line.floor { stroke: #228833; stroke-width: 2; stroke-dasharray: 4 3; }
tfoot tr.floor td { font-style: italic; color: #555; border-top: 2px solid #aaa; }
tfoot tr.floor td.text { white-space: nowrap; }
p.note { font-weight: bold; }
details { margin: .3rem 0; }
summary { cursor: pointer; }
"""

_SCRIPT = """
(function () {
  var tabs = document.querySelectorAll("nav.tabs button");
  function show(board) {
    document.querySelectorAll("section.board").forEach(function (section) {
      section.hidden = section.getAttribute("data-board") !== board;
    });
    tabs.forEach(function (tab) {
      tab.setAttribute("aria-selected", String(tab.getAttribute("data-board") === board));
    });
  }
  tabs.forEach(function (tab) {
    tab.addEventListener("click", function () { show(tab.getAttribute("data-board")); });
  });
  if (tabs.length) { show(tabs[0].getAttribute("data-board")); }
  function cellValue(row, column, numeric) {
    var text = row.cells[column].getAttribute("data-value");
    if (!numeric) { return text; }
    return text === "" ? Infinity : parseFloat(text);
  }
  document.querySelectorAll("table.ranking").forEach(function (table) {
    var headers = table.querySelectorAll("thead th");
    headers.forEach(function (header, column) {
      header.querySelector("button").addEventListener("click", function () {
        var ascending = header.getAttribute("aria-sort") !== "ascending";
        var numeric = header.getAttribute("data-type") === "number";
        headers.forEach(function (other) { other.removeAttribute("aria-sort"); });
        header.setAttribute("aria-sort", ascending ? "ascending" : "descending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = cellValue(a, column, numeric), y = cellValue(b, column, numeric);
          var order = numeric ? (x === y ? 0 : (x < y ? -1 : 1)) : x.localeCompare(y);
          return ascending ? order : -order;
        });
        rows.forEach(function (row) { body.appendChild(row); });
      });
    });
  });
})();
"""


def _header_cell(label: str, numeric: bool, sort: str | None = None) -> str:
    kind = ' data-type="number"' if numeric else ' class="text"'
    sorted_by = f' aria-sort="{sort}"' if sort else ""
    return f'<th scope="col"{kind}{sorted_by}><button type="button">{_h(label)}</button></th>'


def _floor_row(board: Board, columns: Sequence[_Column]) -> str:
    """The floor as a footer row: outside the ranked rows, so sorting never moves it among them."""
    if board.floor is None:
        return ""
    cells = ['<td data-value="">—</td>', f'<td class="text">{_h(FLOOR_LABEL)}</td>', '<td class="text">—</td>']
    cells += [f"<td>{_number(_floor_value(board, column), column.digits)}</td>" for column in columns]
    return f'<tfoot><tr class="floor">{"".join(cells)}</tr></tfoot>'


def _ranking_table(board: Board, index: int) -> str:
    columns = _columns(board)
    headers = [
        _header_cell("Rank", True, "ascending"),
        _header_cell("Method", False),
        _header_cell("Authors", False),
        *(_header_cell(column.label, True) for column in columns),
    ]
    rows = []
    for ranked in board.ranked:
        entry = ranked.entry
        cells = [
            f'<td data-value="{"" if ranked.rank is None else ranked.rank}">{_rank(ranked)}</td>',
            f'<td class="text method" data-value="{_h(entry.method)}">{_h(entry.method)}</td>',
            f'<td class="text" data-value="{_h(entry.authors)}">{_h(entry.authors)}</td>',
        ]
        for column in columns:
            value = _value(entry, column)
            raw = "" if value is None else repr(value)
            cells.append(f'<td data-value="{raw}">{_number(value, column.digits)}</td>')
        rows.append(f'<tr class="entry">{"".join(cells)}</tr>')
    return (
        f'<table class="ranking" id="ranking-{index}"><thead><tr>{"".join(headers)}</tr></thead>'
        f"<tbody>{''.join(rows)}</tbody>{_floor_row(board, columns)}</table>"
    )


def _ticks(limit: float) -> list[float]:
    step = limit / 4.0
    return [step * count for count in range(5)]


def _hausdorff(entry: Entry, family: str) -> tuple[float, float, float]:
    mean, median, p95 = (metric_value(entry.results, f"{family}.{name}") or 0.0 for name in ("mean", "median", "p95"))
    return mean, median, p95


def _chart(board: Board) -> str:
    """Bars of mean Hausdorff (visible from 1.1 on, ``_chart_family``) in rank order, median circles, p95 ticks."""
    label_width, plot_width, row, top = 190, 440, 26, 10
    family, label = _chart_family(board)
    stats = [(ranked, *_hausdorff(ranked.entry, family)) for ranked in board.ranked]
    floor = board.floor_value(f"{family}.mean")
    limit = max([max(mean, median, p95) for _, mean, median, p95 in stats] + [floor or 0.0, 1e-9]) * 1.1
    scale = plot_width / limit
    height = top + row * len(stats) + 34
    parts = [
        f'<svg class="chart" role="img" width="{label_width + plot_width + 30}" height="{height}" '
        f'viewBox="0 0 {label_width + plot_width + 30} {height}"><title>{_h(board.title)}: mean {label} '
        "(bars), median (circles), p95 (red ticks)</title>"
    ]
    for position, (ranked, mean, median, p95) in enumerate(stats):
        y = top + row * position
        name = ranked.entry.method if len(ranked.entry.method) <= 20 else ranked.entry.method[:19] + "…"
        parts += [
            f'<text x="{label_width - 8}" y="{y + 15}" text-anchor="end">{_rank(ranked)}. {_h(name)}</text>',
            f'<rect class="bar" x="{label_width}" y="{y + 3}" width="{mean * scale:.1f}" height="16">'
            f"<title>{_h(ranked.entry.method)}: mean {mean:.3f} mm, median {median:.3f} mm, p95 {p95:.3f} mm"
            "</title></rect>",
            f'<circle class="median" cx="{label_width + median * scale:.1f}" cy="{y + 11}" r="4"/>',
            f'<line class="p95" x1="{label_width + p95 * scale:.1f}" x2="{label_width + p95 * scale:.1f}" '
            f'y1="{y + 1}" y2="{y + 21}"/>',
        ]
    axis_y = top + row * len(stats) + 4
    parts.append(f'<line class="axis" x1="{label_width}" x2="{label_width + plot_width}" y1="{axis_y}" y2="{axis_y}"/>')
    if floor is not None:
        x = label_width + floor * scale
        parts.append(
            f'<line class="floor" x1="{x:.1f}" x2="{x:.1f}" y1="{top}" y2="{axis_y}"><title>{_h(FLOOR_LABEL)}: '
            f"mean {floor:.3f} mm</title></line>"
        )
    for tick in _ticks(limit / 1.1):
        parts.append(
            f'<text x="{label_width + tick * scale:.1f}" y="{axis_y + 16}" text-anchor="middle">{tick:.2f}</text>'
        )
    axis = f"{label[0].upper()}{label[1:]} (mm)"
    parts.append(f'<text x="{label_width + plot_width}" y="{axis_y + 30}" text-anchor="end">{axis}</text>')
    return "".join(parts) + "</svg>"


def _session_table(entry: Entry) -> str:
    by_session = entry.per_session
    sessions = list(by_session.get("hausdorff_mm", {}))
    headers = "".join(f"<th>{_h(label)}</th>" for label, _, _ in _SESSION_METRICS)
    rows = []
    for session in sessions:
        cells = []
        for _, metric, statistic in _SESSION_METRICS:
            value = by_session.get(metric, {}).get(session, {}).get(statistic)
            cells.append(f"<td>{_number(None if value is None else float(value), 3)}</td>")
        rows.append(f'<tr><td class="text">{_h(session)}</td>{"".join(cells)}</tr>')
    head = f'<thead><tr><th class="text">Session</th>{headers}</tr></thead>'
    return f'<table class="sessions">{head}<tbody>{"".join(rows)}</tbody></table>'


def _breakdowns(board: Board) -> str:
    parts = ["<h3>Per-session breakdown</h3>"]
    for ranked in board.ranked:
        entry = ranked.entry
        about = [
            f"<p>{_h(entry.description)}</p>" if entry.description else "",
            f'<p class="meta">submission sha256 <code>{_h(entry.submission_sha256)}</code>, '
            f"{_h(entry.metric_version)}, softprop-data {_h(entry.package_version)}, "
            f"hardware {_h(entry.hardware) or '—'}, submitted {_h(entry.submitted_utc)}</p>",
        ]
        parts.append(
            f'<details class="breakdown"><summary>{_rank(ranked)}. {_h(entry.method)}</summary>'
            f"{''.join(about)}{_session_table(entry)}</details>"
        )
    return "".join(parts)


def _section(board: Board, index: int) -> str:
    notes = "".join(f'<p class="note">{_h(note)}</p>' for note in _notes(board))
    floor = " The dashed green line is the floor (oracle, not ranked)." if board.floor is not None else ""
    label = _chart_family(board)[1]
    return (
        f'<section class="board" id="board-{index}" data-board="{index}" aria-label="{_h(board.title)}">'
        f"<h2>{_h(board.title)}</h2>"
        f'<p class="meta">dataset fingerprint <code>{_h(board.dataset_fingerprint)}</code>, split sha256 '
        f"<code>{_h(board.split_sha256)}</code>{_fingerprints(board, ('<code>', '</code>'))}; "
        f"ranked by <code>{_h(board.metric)}</code> "
        f"({_direction(board.metric)}); click a column header to sort.</p>{notes}"
        f"{_ranking_table(board, index)}<figure>{_chart(board)}<figcaption>Mean {label} per method "
        f"(bars), median (circles) and p95 (red ticks).{floor}</figcaption></figure>"
        f"{_breakdowns(board)}</section>"
    )


def render_html(made: Sequence[Board]) -> str:
    tabs = "".join(
        f'<button type="button" role="tab" data-board="{index}">{_h(board.title)}</button>'
        for index, board in enumerate(made)
    )
    sections = "".join(_section(board, index) for index, board in enumerate(made))
    empty = "" if made else "<p>No entries yet: add one with <code>softprop-data leaderboard submit</code>.</p>"
    intro = _h(INTRO).replace("`", "")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>softprop-data leaderboard</title><style>{_STYLE}</style></head><body>"
        f'<h1>softprop-data leaderboard</h1><p class="intro">{intro}</p>'
        f'<nav class="tabs" role="tablist">{tabs}</nav>{empty}{sections}'
        f"<script>{_SCRIPT}</script></body></html>\n"
    )


# -- files ----------------------------------------------------------------------------------


def write_board(
    entries: Sequence[Entry], output: str | os.PathLike[str], metric: str | None = None, *, overwrite: bool = False
) -> list[Path]:
    """Write README.md, index.html and entries/*.json into ``output``, listed in its render manifest.

    Each board ranks by ``metric``, or where it is None by its version's (``ranking.default_metric``).

    A file there that render did not write is refused (``OutputExistsError``) unless ``overwrite``
    (``softprop_data.leaderboard.published``); other siblings are left alone. Returns the paths
    written, the manifest aside.
    """
    folder = Path(output)
    claim_folder(folder, overwrite)
    made = boards(entries, metric)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise output_error(folder, error) from None
    pages = [folder / "README.md", folder / "index.html"]
    write_page(pages[0], render_markdown(made))
    write_page(pages[1], render_html(made))
    written = [*pages, *write_entries(folder / ENTRIES, entries)]
    write_manifest(folder, written)
    return written
