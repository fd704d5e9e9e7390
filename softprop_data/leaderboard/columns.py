"""The columns both published pages show, and the small formatting rules they share.

A board's columns put the metric it ranks by first (``columns``); 1.1 boards add HD95. Numbers print
with a fixed count of digits, a missing one as "—"; a board's notes are its version's label, why it is
not ranked and why it has no floor row.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.ranking import Board, Ranked, default_metric, higher_is_better, metric_value

__all__ = [
    "COLUMNS",
    "SESSION_METRICS",
    "Column",
    "chart_family",
    "columns",
    "direction",
    "fingerprints",
    "floor_value",
    "h",
    "notes",
    "number",
    "rank_text",
    "value",
]


def h(text: object) -> str:
    """``text`` escaped for HTML, quotes included."""
    return html.escape(str(text), quote=True)


@dataclass(frozen=True)
class Column:
    label: str
    metric: str | None  # None: a text column
    digits: int = 3


COLUMNS = (
    Column("Hausdorff mean (mm)", "hausdorff_mm.mean"),
    Column("Hausdorff median (mm)", "hausdorff_mm.median"),
    Column("Hausdorff p95 (mm)", "hausdorff_mm.p95"),
    Column("Chamfer mean (mm)", "chamfer_mm.mean"),
    Column("F-score@5mm", "fscore@5mm.mean"),
    Column("Visible Hausdorff mean (mm)", "visible_hausdorff_mm.mean"),
    Column("Runtime (ms/frame)", "runtime", 2),
)
HD95 = Column("HD95 mean (mm)", "hd95_mm.mean")  # softprop-metrics/1.1 on
SESSION_METRICS = (
    ("Hausdorff mean (mm)", "hausdorff_mm", "mean"),
    ("Hausdorff median (mm)", "hausdorff_mm", "median"),
    ("Hausdorff p95 (mm)", "hausdorff_mm", "p95"),
    ("Chamfer mean (mm)", "chamfer_mm", "mean"),
    ("F-score@5mm", "fscore@5mm", "mean"),
    ("Visible Hausdorff mean (mm)", "visible_hausdorff_mm", "mean"),
)


def columns(board: Board) -> list[Column]:
    """The board's columns, the one it ranks by first."""
    columns = list(COLUMNS)
    if not board.legacy:
        columns.insert(columns.index(COLUMNS[3]), HD95)
    ranking = next((column for column in columns if column.metric == board.metric), None)
    if ranking is not None:
        columns.remove(ranking)
    return [ranking or Column(board.metric, board.metric), *columns]


def chart_family(board: Board) -> tuple[str, str]:
    """The Hausdorff the chart draws, and its label: the board's ranking one, or its version's default's."""
    name = board.metric.split(".")[0]
    if name not in ("hausdorff_mm", "visible_hausdorff_mm"):
        name = default_metric(board.metric_version).split(".")[0]
    return name, "visible Hausdorff" if name.startswith("visible_") else "Hausdorff"


def value(entry: Entry, column: Column) -> float | None:
    if column.metric == "runtime":
        return entry.runtime_ms_per_frame
    return None if column.metric is None else metric_value(entry.results, column.metric)


def floor_value(board: Board, column: Column) -> float | None:
    return None if column.metric in (None, "runtime") else board.floor_value(column.metric)


def rank_text(ranked: Ranked) -> str:
    return "—" if ranked.rank is None else str(ranked.rank)


def notes(board: Board) -> list[str]:
    """What the reader must know about the board's numbers: its version's label, no metric, no floor."""
    return [note for note in (board.version_label, board.metric_note, board.floor_note) if note]


def fingerprints(board: Board, code: tuple[str, str] = ("", "")) -> str:
    """The board's scoring fingerprint (schema-checked hex), or that its entries read different data."""
    found = [f"{code[0]}{sha[:16]}…{code[1]}" for sha in board.scoring_fingerprints]
    if len(found) > 1:
        return f", scoring fingerprints differ ({', '.join(found)}): its entries were scored on different data"
    return f", scoring fingerprint {found[0]}" if found else ""


def number(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def direction(metric: str) -> str:
    return "higher is better" if higher_is_better(metric) else "lower is better"
