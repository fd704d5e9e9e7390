"""The frames behind an entry's numbers: ``submit`` picks them from the scores and stores their clouds.

``submit`` holds the dataset, the labels and the submission, so it is where the viewer's frames are
made (``viewer_frames``): from the scorer's own ``per_frame.csv`` it picks the three worst scored
(frame, view) rows of three different frames and the median row by ``hausdorff_mm``
(``pick_frames``), reads those frames again through the scorer's own reader (``scoring.inputs.frame_jobs``,
so the ground truth and the prediction are the clouds scoring compared, in the body frame, a
whole-body ``/views/all`` prediction against each view's cloud), measures each point's distance to
the other cloud, and stores both clouds downsampled (``viewer_data.encode_cloud``).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.leaderboard.viewer_data import VIEWER_FRAMES, check_viewer, encode_cloud

__all__ = ["Pick", "pick_frames", "read_rows", "viewer_frames"]

PathLike = str | os.PathLike[str]
METRIC = "hausdorff_mm"
_WORST = VIEWER_FRAMES - 1


@dataclass(frozen=True)
class Pick:
    """One scored (frame, view) row picked for the viewer: ``worst`` or ``median``."""

    pick: str
    frame_uid: str
    session_id: str
    view: str
    hausdorff_mm: float


def read_rows(per_frame: Path) -> list[Pick]:
    """Every row of the scorer's ``per_frame.csv`` with a finite ``hausdorff_mm`` (``pick`` left empty)."""
    rows = []
    with per_frame.open(newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            try:
                value = float(row.get(METRIC) or "nan")
            except ValueError:
                continue
            if math.isfinite(value):
                rows.append(Pick("", row["frame_uid"], row["session_id"], row["view"], value))
    return rows


def pick_frames(rows: Sequence[Pick]) -> list[Pick]:
    """The three worst rows of three different frames, then the median row of another frame (fewer if too few).

    Worst first, by ``hausdorff_mm`` (ties: the smaller frame uid, then view); the median is the lower
    median of every row, or the nearest row to it whose frame is not one of the worst.
    """
    ordered = sorted(rows, key=lambda row: (row.hausdorff_mm, row.frame_uid, row.view))
    picked: list[Pick] = []
    for row in reversed(ordered):
        if len(picked) == _WORST:
            break
        if row.frame_uid not in {found.frame_uid for found in picked}:
            picked.append(Pick("worst", row.frame_uid, row.session_id, row.view, row.hausdorff_mm))
    taken = {found.frame_uid for found in picked}
    middle = (len(ordered) - 1) // 2
    for position in sorted(range(len(ordered)), key=lambda index: (abs(index - middle), index)):
        row = ordered[position]
        if row.frame_uid not in taken:
            picked.append(Pick("median", row.frame_uid, row.session_id, row.view, row.hausdorff_mm))
            break
    return picked


def _frame(pick: Pick, prediction: Any, truth: Any, rotation: Any) -> dict[str, Any]:
    from softprop_data.metrics import frame_seed, nearest_distances

    pred = np.asarray(prediction, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    seed = frame_seed(pick.frame_uid)
    return {
        "pick": pick.pick,
        "frame_uid": pick.frame_uid,
        "session_id": pick.session_id,
        "view": pick.view,
        "hausdorff_mm": pick.hausdorff_mm,
        "points": {"truth": len(gt), "prediction": len(pred)},
        "camera": None if rotation is None else [float(value) for value in np.asarray(rotation).reshape(-1)],
        "truth": encode_cloud(gt, nearest_distances(gt, pred), seed, f"frame {pick.frame_uid}, truth"),
        "prediction": encode_cloud(pred, nearest_distances(pred, gt), seed + 1, f"frame {pick.frame_uid}, prediction"),
    }


def viewer_frames(
    dataset: PathLike, submission: PathLike, labels: PathLike | None, per_frame: Path, where: str
) -> dict[str, Any] | None:
    """The entry's ``viewer``: its picked frames' clouds as scored; None where no row has a finite Hausdorff."""
    from softprop_data.scoring.inputs import frame_jobs
    from softprop_data.scoring.labels import open_scored_dataset
    from softprop_data.scoring.submission import open_submission

    picks = pick_frames(read_rows(per_frame))
    if not picks:
        return None
    wanted = {(pick.frame_uid, pick.view): pick for pick in picks}
    found: dict[tuple[str, str], dict[str, Any]] = {}
    with open_scored_dataset(dataset, labels) as opened, open_submission(submission) as predictions:
        order = sorted({pick.frame_uid for pick in picks})
        for job in frame_jobs(opened, predictions, order, floor=False):
            pick = wanted.get((job.frame_uid, job.view))
            if pick is not None:
                rotation = None if job.geometry is None else job.geometry.T_view_body[:3, :3]
                found[(job.frame_uid, job.view)] = _frame(pick, job.pred, job.gt, rotation)
    missing = [key for key in wanted if key not in found]
    if missing:
        raise LeaderboardError(
            f"{where}: the scored frame {missing[0][0]} (view {missing[0][1]}) is not in the data read again; "
            "please report this"
        )
    viewer = {"metric": METRIC, "frames": [found[(pick.frame_uid, pick.view)] for pick in picks]}
    check_viewer(viewer, where)
    return viewer
