"""What both published pages say: the two opening sentences, each group's heading, and the details below the boards."""

from __future__ import annotations

__all__ = ["ABOUT", "GROUP_NOTES", "INTRO"]

INTRO = (
    "The published softprop-data leaderboard ranks methods that predict a soft body's 3-D shape from the cameras "
    "inside it, by the distance in mm between each prediction and the depth cameras' cloud on held-out test frames "
    "(lower is better), every number recomputed here from the submitted predictions. "
    "To submit, predict the test frames of a board's split (leaderboard/presets/) and run "
    "`softprop-data leaderboard submit` (docs/leaderboard.md)."
)
"""The two sentences every page opens with: what is measured, and how to submit."""

ABOUT = (
    "Every number was recomputed by `softprop-data leaderboard submit` from the submitted predictions, against test "
    "labels kept private; none is taken from the submitter (runtime and hardware are as reported). Each entry "
    "carries its dataset fingerprint, split sha256, metric version and package version, and `entries/*.json` holds "
    "one reviewable file per entry (`softprop-data leaderboard import entries/` rebuilds the store from them; "
    "`softprop-data leaderboard render -o leaderboard/` regenerates the pages; the working store, "
    "`leaderboard.sqlite`, stays out of git). Boards never mix metric versions. Rows marked reference are the "
    "maintainers' baselines (knn, rest: `scripts/reference-entries`); where the dataset carries noiseless truth, "
    "each board also shows its floor, the oracle at 10,000 points, as a reference row that is never ranked. "
    "The viewers draw each entry's three worst test frames and its median one by per-frame Hausdorff, from "
    "`viewers/*.js` beside the page. Ranking, ties and the store: docs/leaderboard.md."
)
"""The details, below the boards."""

GROUP_NOTES = {
    "v2": "The v2 presets: one official board each.",
    "legacy": "v1 boards and every softprop-metrics/1.0 board, kept as they were published; not the current benchmark.",
    "other": "Boards on datasets that are no preset.",
}
