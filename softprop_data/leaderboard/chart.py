"""The page's SVG bar chart of a board and each entry's per-session breakdown (inline, nothing from outside)."""

from __future__ import annotations

from softprop_data.leaderboard.columns import SESSION_METRICS, chart_family, h, number, rank_text
from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.ranking import Board, metric_value
from softprop_data.leaderboard.versions import FLOOR_LABEL

__all__ = ["breakdowns", "chart"]


def _ticks(limit: float) -> list[float]:
    step = limit / 4.0
    return [step * count for count in range(5)]


def _hausdorff(entry: Entry, family: str) -> tuple[float, float, float]:
    mean, median, p95 = (metric_value(entry.results, f"{family}.{name}") or 0.0 for name in ("mean", "median", "p95"))
    return mean, median, p95


def chart(board: Board) -> str:
    """Bars of mean Hausdorff (visible from 1.1 on, ``chart_family``) in rank order, median circles, p95 ticks."""
    label_width, plot_width, row, top = 190, 440, 26, 10
    family, label = chart_family(board)
    stats = [(ranked, *_hausdorff(ranked.entry, family)) for ranked in board.ranked]
    floor = board.floor_value(f"{family}.mean")
    limit = max([max(mean, median, p95) for _, mean, median, p95 in stats] + [floor or 0.0, 1e-9]) * 1.1
    scale = plot_width / limit
    height = top + row * len(stats) + 34
    parts = [
        f'<svg class="chart" role="img" width="{label_width + plot_width + 30}" height="{height}" '
        f'viewBox="0 0 {label_width + plot_width + 30} {height}"><title>{h(board.title)}: mean {label} '
        "(bars), median (circles), p95 (red ticks)</title>"
    ]
    for position, (ranked, mean, median, p95) in enumerate(stats):
        y = top + row * position
        name = ranked.entry.method if len(ranked.entry.method) <= 20 else ranked.entry.method[:19] + "…"
        parts += [
            f'<text x="{label_width - 8}" y="{y + 15}" text-anchor="end">{rank_text(ranked)}. {h(name)}</text>',
            f'<rect class="bar" x="{label_width}" y="{y + 3}" width="{mean * scale:.1f}" height="16">'
            f"<title>{h(ranked.entry.method)}: mean {mean:.3f} mm, median {median:.3f} mm, p95 {p95:.3f} mm"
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
            f'<line class="floor" x1="{x:.1f}" x2="{x:.1f}" y1="{top}" y2="{axis_y}"><title>{h(FLOOR_LABEL)}: '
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
    headers = "".join(f"<th>{h(label)}</th>" for label, _, _ in SESSION_METRICS)
    rows = []
    for session in sessions:
        cells = []
        for _, metric, statistic in SESSION_METRICS:
            value = by_session.get(metric, {}).get(session, {}).get(statistic)
            cells.append(f"<td>{number(None if value is None else float(value), 3)}</td>")
        rows.append(f'<tr><td class="text">{h(session)}</td>{"".join(cells)}</tr>')
    head = f'<thead><tr><th class="text">Session</th>{headers}</tr></thead>'
    return f'<table class="sessions">{head}<tbody>{"".join(rows)}</tbody></table>'


def breakdowns(board: Board) -> str:
    parts = ["<h3>Per-session breakdown</h3>"]
    for ranked in board.ranked:
        entry = ranked.entry
        about = [
            f"<p>{h(entry.description)}</p>" if entry.description else "",
            f'<p class="meta">submission sha256 <code>{h(entry.submission_sha256)}</code>, '
            f"{h(entry.metric_version)}, softprop-data {h(entry.package_version)}, "
            f"hardware {h(entry.hardware) or '—'}, submitted {h(entry.submitted_utc)}</p>",
        ]
        parts.append(
            f'<details class="breakdown"><summary>{rank_text(ranked)}. {h(entry.method)}</summary>'
            f"{''.join(about)}{_session_table(entry)}</details>"
        )
    return "".join(parts)
