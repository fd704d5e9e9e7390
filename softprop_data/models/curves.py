"""Learning curves of a run: ``curves.csv`` and ``curves.png`` in its folder, and its summary lines.

``curves.csv`` has one row per evaluation: ``step`` (optimizer steps so far), ``epoch`` (the epoch
that step lies in), ``train_loss`` (the mean training loss since the previous row), ``val_loss``
and ``val_chamfer_mm`` (on the split's val part; empty without one), and ``seconds`` (wall time
of the run so far, over every resume). ``curves.png`` draws train and val loss against steps on a
log axis with numpy and OpenCV only, from the CSV's text: the same CSV gives the same bytes.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import atomic_destination

__all__ = ["CURVES_CSV", "CURVES_PNG", "curves_csv", "curves_png", "summary_lines", "write_curves"]

CURVES_CSV = "curves.csv"
CURVES_PNG = "curves.png"
COLUMNS = ("step", "epoch", "train_loss", "val_loss", "val_chamfer_mm", "seconds")

_WIDTH, _HEIGHT = 720, 432
_LEFT, _RIGHT, _TOP, _BOTTOM = 78, 20, 34, 52
_TRAIN, _VAL = (180, 119, 31), (14, 127, 255)  # BGR: blue, orange
_GRID, _INK = (225, 225, 225), (40, 40, 40)
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def _number(value: float | None, digits: str = ".9g") -> str:
    return "" if value is None else format(float(value), digits)


def curves_csv(history: Sequence[Mapping[str, Any]], has_val: bool) -> str:
    """The CSV text of a run's evaluation rows (those with a ``step``: rows of older runs carry epochs only)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    seconds = 0.0
    for row in history:
        seconds += float(row["seconds"])
        if "step" not in row:
            continue
        val = row["val_loss"] if has_val else None
        writer.writerow(
            [
                row["step"],
                row["epoch"],
                _number(row["train_loss"]),
                _number(val),
                _number(row["val_chamfer_mm"] if has_val else None),
                _number(seconds, ".3f"),
            ]
        )
    return out.getvalue()


def _series(text: str) -> tuple[list[float], list[float], list[tuple[float, float]]]:
    """steps, train losses and (step, val loss) pairs from the CSV text."""
    steps, train, val = [], [], []
    for row in csv.DictReader(io.StringIO(text)):
        steps.append(float(row["step"]))
        train.append(float(row["train_loss"]))
        if row["val_loss"]:
            val.append((float(row["step"]), float(row["val_loss"])))
    return steps, train, val


def _log_ticks(low: float, high: float) -> list[float]:
    """Tick values between 10**low and 10**high: decades, and 2 and 5 of each when there are few."""
    decades = range(math.floor(low), math.ceil(high) + 1)
    ticks = [10.0**power for power in decades]
    if high - low < 2:
        ticks = sorted(tick * factor for tick in ticks for factor in (1, 2, 5))
    return [tick for tick in ticks if low - 1e-9 <= math.log10(tick) <= high + 1e-9]


def curves_png(text: str) -> bytes:
    """``curves.png`` for the CSV text ``text``: train (blue) and val (orange) loss against steps, log y."""
    import cv2

    image: npt.NDArray[np.uint8] = np.full((_HEIGHT, _WIDTH, 3), 255, dtype=np.uint8)
    steps, train, val = _series(text)
    values = [value for value in [*train, *(loss for _, loss in val)] if value > 0]
    low, high = (math.log10(min(values)), math.log10(max(values))) if values else (-1.0, 0.0)
    if high - low < 0.3:
        low, high = low - 0.15, high + 0.15
    span_x = max(steps, default=1.0) or 1.0
    plot_w, plot_h = _WIDTH - _LEFT - _RIGHT, _HEIGHT - _TOP - _BOTTOM

    def point(step: float, loss: float) -> tuple[int, int]:
        y = (math.log10(max(loss, 1e-30)) - low) / (high - low)
        return round(_LEFT + plot_w * step / span_x), round(_TOP + plot_h * (1.0 - y))

    for tick in _log_ticks(low, high):
        _, y = point(0.0, tick)
        cv2.line(image, (_LEFT, y), (_LEFT + plot_w, y), _GRID, 1)
        cv2.putText(image, f"{tick:.3g}", (6, y + 4), _FONT, 0.4, _INK, 1, cv2.LINE_AA)
    for index in range(6):
        step = span_x * index / 5
        x = round(_LEFT + plot_w * index / 5)
        cv2.line(image, (x, _TOP + plot_h), (x, _TOP + plot_h + 4), _INK, 1)
        cv2.putText(image, f"{step:.0f}", (x - 12, _TOP + plot_h + 18), _FONT, 0.4, _INK, 1, cv2.LINE_AA)
    cv2.rectangle(image, (_LEFT, _TOP), (_LEFT + plot_w, _TOP + plot_h), _INK, 1)
    for colour, series in ((_TRAIN, list(zip(steps, train, strict=True))), (_VAL, val)):
        points = [point(step, loss) for step, loss in series]
        if len(points) > 1:
            cv2.polylines(image, [np.array(points, dtype=np.int32)], False, colour, 2, cv2.LINE_AA)
        for centre in points:
            cv2.circle(image, centre, 3, colour, -1, cv2.LINE_AA)
    cv2.putText(image, "step", (_LEFT + plot_w // 2 - 14, _HEIGHT - 12), _FONT, 0.45, _INK, 1, cv2.LINE_AA)
    cv2.putText(image, "loss (log scale)", (6, 20), _FONT, 0.45, _INK, 1, cv2.LINE_AA)
    legend = [("train loss", _TRAIN)] + ([("val loss", _VAL)] if val else [])
    for row, (label, colour) in enumerate(legend):
        y = _TOP + 16 + 18 * row
        cv2.line(image, (_LEFT + plot_w - 120, y - 4), (_LEFT + plot_w - 96, y - 4), colour, 2, cv2.LINE_AA)
        cv2.putText(image, label, (_LEFT + plot_w - 90, y), _FONT, 0.45, _INK, 1, cv2.LINE_AA)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image as PNG
        raise RuntimeError("OpenCV could not encode the learning curves")
    return bytes(encoded.tobytes())


def write_curves(folder: Path, history: Sequence[Mapping[str, Any]], has_val: bool) -> None:
    """Write ``curves.csv`` and ``curves.png`` into the run folder (each atomically)."""
    text = curves_csv(history, has_val)
    with atomic_destination(folder / CURVES_CSV) as temporary:
        temporary.write_text(text, encoding="utf-8")
    with atomic_destination(folder / CURVES_PNG) as temporary:
        temporary.write_bytes(curves_png(text))


def summary_lines(run: Mapping[str, Any], folder: Path) -> list[str]:
    """What ``train`` prints: one line per evaluation, then the run's size and its best checkpoint."""
    lines = []
    for record in run["history"]:
        budget = ", budget reached" if record["stopped_by_budget"] else ""
        where = f"step {record['step']:>6}" if "step" in record else f"epoch {record['epoch']:>3}"
        lines.append(
            f"  {where}: train {record['train_loss']:.4f}, val {record['val_loss']:.4f} "
            f"({record['steps']} steps, {record['seconds']:.0f} s{budget})"
        )
    best = run["best"]
    chosen = "" if best is None else f"step {best['step']}" if "step" in best else f"epoch {best['epoch']}"
    by = "lowest val loss" if run.get("selection", "val") == "val" else "lowest train loss: the split has no val part"
    lines.append(
        f"{folder}: {run['model']['model']}, {run['parameters']['total']:,} weights "
        f"(KNN would store {run['knn_stored_floats']:,} floats); best.pt at {chosen or 'none'} ({by})"
    )
    return lines
