"""The page's viewers: one per entry with stored frames, its data file beside the page, the board's colour scale.

Each entry's frames go to ``viewers/<entry file stem>.js``, one line of script that puts the entry's
viewer JSON into ``window.SOFTPROP_VIEWERS``; the page loads every file by ``<script src>``, which
works from file://. The colours are shared by every viewer of a board: from 0 mm to the 95th
percentile of every distance the board's viewers hold, rounded up to 1, 2, 2.5 or 5 times a power of
ten; a point farther than that has the last colour.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from softprop_data.leaderboard.columns import h, rank_text
from softprop_data.leaderboard.entries import Entry, entry_file_name
from softprop_data.leaderboard.errors import EntryError
from softprop_data.leaderboard.published import VIEWER_PREFIX, VIEWERS
from softprop_data.leaderboard.ranking import Board
from softprop_data.leaderboard.viewer_data import VIEWER_BUDGET, decode_cloud, viewer_json

__all__ = ["NO_VIEWER", "board_scale", "viewer_file", "viewer_id", "viewers_html"]

_NICE = (1.0, 2.0, 2.5, 5.0, 10.0)
NO_VIEWER = "submitted before entries kept their frames: submit it again (leaderboard submit) to show them here"


def viewer_id(entry: Entry) -> str:
    """The entry's viewer id and data file stem: its entry file's name without ``.json`` (file-system safe)."""
    return entry_file_name(entry).removesuffix(".json")


def viewer_file(entry: Entry) -> tuple[str, str]:
    """(``viewers/<id>.js``, its text) of an entry with stored frames; refuses one over the budget."""
    if entry.viewer is None:
        raise ValueError("the entry has no viewer frames")
    text = f'{VIEWER_PREFIX}"{viewer_id(entry)}"]={viewer_json(entry.viewer)};\n'
    if len(text.encode("utf-8")) > VIEWER_BUDGET:
        raise EntryError(
            f"entry {viewer_id(entry)}: its viewer data takes {len(text):,} bytes, over the budget of "
            f"{VIEWER_BUDGET:,}; submit it again with this softprop-data"
        )
    return f"{VIEWERS}/{viewer_id(entry)}.js", text


def _nice_ceiling(value: float) -> float:
    if not math.isfinite(value) or value <= 0:
        return 1.0
    power = 10.0 ** math.floor(math.log10(value))
    return next(power * step for step in _NICE if power * step >= value * (1 - 1e-12))


def board_scale(board: Board) -> float | None:
    """The board's shared colour scale in mm, or None where no entry of it has stored frames."""
    distances = [
        decode_cloud(frame[name])[1]
        for ranked in board.ranked
        if ranked.entry.viewer is not None
        for frame in ranked.entry.viewer["frames"]
        for name in ("truth", "prediction")
    ]
    if not distances:
        return None
    return _nice_ceiling(float(np.percentile(np.concatenate(distances), 95)))


def _figure(ranked_label: str, entry: Entry, scale: float) -> str:
    assert entry.viewer is not None
    picks, worst = [], 0
    for position, frame in enumerate(entry.viewer["frames"]):
        worst += frame["pick"] == "worst"
        name = f"worst {worst}" if frame["pick"] == "worst" else "median"
        picks.append(
            f'<button type="button" data-frame="{position}" aria-pressed="{str(position == 0).lower()}" '
            f'title="frame {h(frame["frame_uid"])}, session {h(frame["session_id"])}">'
            f"{name}: {float(frame['hausdorff_mm']):.1f} mm</button>"
        )
    shows = "".join(
        f'<button type="button" data-show="{mode}" aria-pressed="{str(mode == "both").lower()}">{mode}</button>'
        for mode in ("both", "truth", "prediction")
    )
    return (
        f'<figure class="viewer" data-viewer="{h(viewer_id(entry))}" data-scale="{scale!r}">'
        f'<figcaption>{ranked_label}</figcaption><div class="picks">{" ".join(picks)}</div>'
        f'<canvas width="384" height="300" aria-label="3-D view of {h(entry.method)}\'s frames"></canvas>'
        f'<div class="show">Show: {shows}</div><p class="caption"></p></figure>'
    )


def _label(ranked_text: str, entry: Entry) -> str:
    badge = '<span class="badge">reference</span>' if entry.reference else ""
    return f"<strong>{ranked_text}. {h(entry.method)}</strong>{badge}"


def viewers_html(board: Board) -> str:
    """The board's viewers part: the legend and a viewer per entry with frames; says which entries have none."""
    if board.legacy:
        return ""
    without = [ranked for ranked in board.ranked if ranked.entry.viewer is None]
    note = ""
    if without:
        names = ", ".join(h(ranked.entry.method) for ranked in without)
        note = f'<p class="no-viewer">No viewer for {names}: {NO_VIEWER}.</p>'
    scale = board_scale(board)
    if scale is None:
        return f"<h3>The frames behind the numbers</h3>{note}"
    figures: Sequence[str] = [
        _figure(_label(rank_text(ranked), ranked.entry), ranked.entry, scale)
        for ranked in board.ranked
        if ranked.entry.viewer is not None
    ]
    legend = (
        '<p class="legend">Each entry\'s three worst test frames and its median one by Hausdorff: the ground truth '
        "(circles) and the prediction (squares) as the scoring placed them, downsampled, each point coloured by "
        f'its distance to the other cloud: 0 mm <span class="ramp"></span> {scale:g} mm and beyond (one scale for '
        "the whole board). Drag to rotate, wheel to zoom, double-click to reset.</p>"
    )
    return f'<h3>The frames behind the numbers</h3>{legend}<div class="viewers">{"".join(figures)}</div>{note}'
