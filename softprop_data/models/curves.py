"""Learning curves of a run: ``curves.csv`` and ``curves.png`` in its folder, and its summary lines.

``curves.csv`` has one row per evaluation: ``step`` (optimizer steps so far), ``epoch`` (the epoch
that step lies in), ``train_loss`` (the mean training loss since the previous row), ``val_loss``
and ``val_chamfer_mm`` (on the split's val part; empty without one), and ``seconds`` (wall time
of the run so far, over every resume). ``curves.png`` draws train and val loss against steps on a
log axis with numpy and OpenCV only, from the CSV's text: the same CSV gives the same bytes.
``loss_panel`` draws such a panel for any named (step, loss) series (benchmarks/fig5_decoders.py
uses it too).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import atomic_destination

__all__ = [
    "CURVES_CSV",
    "CURVES_PNG",
    "PLATEAU_GAIN",
    "PLATEAU_WINDOW",
    "curves_csv",
    "curves_png",
    "loss_panel",
    "summary_lines",
    "trend_gain",
    "write_curves",
]

CURVES_CSV = "curves.csv"
CURVES_PNG = "curves.png"
COLUMNS = ("step", "epoch", "train_loss", "val_loss", "val_chamfer_mm", "seconds")

_WIDTH, _HEIGHT = 720, 432
_LEFT, _RIGHT, _TOP, _BOTTOM = 78, 20, 34, 52
_TRAIN, _VAL = (180, 119, 31), (14, 127, 255)  # BGR: blue, orange
_GRID, _INK = (225, 225, 225), (40, 40, 40)
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX

Colour = tuple[int, int, int]  # BGR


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


def _series(text: str) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """(step, train loss) and (step, val loss) pairs from the CSV text."""
    train, val = [], []
    for row in csv.DictReader(io.StringIO(text)):
        if row["train_loss"]:  # empty in a row of no step (a residual run's step 0)
            train.append((float(row["step"]), float(row["train_loss"])))
        if row["val_loss"]:
            val.append((float(row["step"]), float(row["val_loss"])))
    return train, val


def _log_ticks(low: float, high: float, fine: bool = False) -> list[float]:
    """Tick values between 10**low and 10**high: decades, and 2 and 5 of each when there are few;
    every digit of each when ``fine`` and the axis spans under one decade."""
    decades = range(math.floor(low), math.ceil(high) + 1)
    factors = range(1, 10) if fine and high - low < 1 else (1, 2, 5) if high - low < 2 else (1,)
    ticks = sorted(10.0**power * factor for power in decades for factor in factors)
    return [tick for tick in ticks if low - 1e-9 <= math.log10(tick) <= high + 1e-9]


@dataclass(frozen=True)
class _Axes:
    """The plot area of a panel in pixels, steps 0..span_x across it and log10 losses low..high up it."""

    width: int
    height: int
    span_x: float
    low: float
    high: float

    @classmethod
    def fitting(
        cls, series: Mapping[str, Sequence[tuple[float, float]]], size: tuple[int, int], margin: float
    ) -> _Axes:
        values = [loss for points in series.values() for _, loss in points if loss > 0]
        low, high = (math.log10(min(values)), math.log10(max(values))) if values else (-1.0, 0.0)
        if high - low < 0.3:
            low, high = low - 0.15, high + 0.15
        padding = margin * (high - low)
        low, high = low - padding, high + padding
        span_x = max((step for points in series.values() for step, _ in points), default=1.0) or 1.0
        return cls(size[0] - _LEFT - _RIGHT, size[1] - _TOP - _BOTTOM, span_x, low, high)

    def pixel(self, step: float, loss: float) -> tuple[int, int]:
        y = (math.log10(max(loss, 1e-30)) - self.low) / (self.high - self.low)
        return round(_LEFT + self.width * step / self.span_x), round(_TOP + self.height * (1.0 - y))


def _draw_axes(image: npt.NDArray[np.uint8], axes: _Axes, fine_ticks: bool) -> None:
    """Grid lines and labels at the log ticks, six step ticks along the bottom, and the frame."""
    import cv2

    bottom = _TOP + axes.height
    for tick in _log_ticks(axes.low, axes.high, fine_ticks):
        _, y = axes.pixel(0.0, tick)
        cv2.line(image, (_LEFT, y), (_LEFT + axes.width, y), _GRID, 1)
        cv2.putText(image, f"{tick:.3g}", (6, y + 4), _FONT, 0.4, _INK, 1, cv2.LINE_AA)
    for index in range(6):
        x = round(_LEFT + axes.width * index / 5)
        cv2.line(image, (x, bottom), (x, bottom + 4), _INK, 1)
        cv2.putText(image, f"{axes.span_x * index / 5:.0f}", (x - 12, bottom + 18), _FONT, 0.4, _INK, 1, cv2.LINE_AA)
    cv2.rectangle(image, (_LEFT, _TOP), (_LEFT + axes.width, bottom), _INK, 1)


def _draw_curve(
    image: npt.NDArray[np.uint8], axes: _Axes, points: Sequence[tuple[float, float]], colour: Colour
) -> None:
    import cv2

    pixels = [axes.pixel(step, loss) for step, loss in points]
    if len(pixels) > 1:
        cv2.polylines(image, [np.array(pixels, dtype=np.int32)], False, colour, 2, cv2.LINE_AA)
    for centre in pixels:
        cv2.circle(image, centre, 3, colour, -1, cv2.LINE_AA)


def _draw_legend(image: npt.NDArray[np.uint8], axes: _Axes, colours: Mapping[str, Colour]) -> None:
    """One line per label in the top right corner, as far in as the widest label needs (120 px at least)."""
    import cv2

    widest = max((cv2.getTextSize(label, _FONT, 0.45, 1)[0][0] for label in colours), default=0)
    left = _LEFT + axes.width - max(120, widest + 40)
    for row, (label, colour) in enumerate(colours.items()):
        y = _TOP + 16 + 18 * row
        cv2.line(image, (left, y - 4), (left + 24, y - 4), colour, 2, cv2.LINE_AA)
        cv2.putText(image, label, (left + 30, y), _FONT, 0.45, _INK, 1, cv2.LINE_AA)


def loss_panel(
    series: Mapping[str, Sequence[tuple[float, float]]],
    colours: Mapping[str, Colour],
    size: tuple[int, int] = (_WIDTH, _HEIGHT),
    title: str = "loss (log scale)",
    *,
    fine_ticks: bool = False,
    margin: float = 0.0,
) -> npt.NDArray[np.uint8]:
    """A BGR image ``size`` (width, height) wide and high: each named series of (step, loss) points as a
    curve in its colour against steps, on a log loss axis, with ``title`` above and every name in the legend.
    ``fine_ticks`` labels every digit of a decade when the losses span less than one; ``margin`` is the
    share of the loss axis left free above and below the curves, so that they clear the frame."""
    import cv2

    image: npt.NDArray[np.uint8] = np.full((size[1], size[0], 3), 255, dtype=np.uint8)
    axes = _Axes.fitting(series, size, margin)
    _draw_axes(image, axes, fine_ticks)
    for name, points in series.items():
        _draw_curve(image, axes, points, colours[name])
    cv2.putText(image, "step", (_LEFT + axes.width // 2 - 14, size[1] - 12), _FONT, 0.45, _INK, 1, cv2.LINE_AA)
    cv2.putText(image, title, (6, 20), _FONT, 0.45, _INK, 1, cv2.LINE_AA)
    _draw_legend(image, axes, {name: colours[name] for name in series})
    return image


def curves_png(text: str) -> bytes:
    """``curves.png`` for the CSV text ``text``: train (blue) and val (orange) loss against steps, log y."""
    import cv2

    train, val = _series(text)
    series = {"train loss": train, **({"val loss": val} if val else {})}
    image = loss_panel(series, {"train loss": _TRAIN, "val loss": _VAL})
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


PLATEAU_WINDOW = 5
PLATEAU_GAIN = 0.02
"""The plateau rule: the mean val loss of the last 5 evaluations improves on the mean of the 5 before by under 2%."""


def trend_gain(history: Sequence[Mapping[str, Any]], window: int = PLATEAU_WINDOW) -> float | None:
    """How much the val loss's trend improved: (mean of the ``window`` rows before the last ``window`` - mean of
    the last ``window``) / the former, over the rows with a val part; negative where it rose. None without a val
    part, with fewer than 2 x ``window`` rows, or where the earlier mean is not positive."""
    losses = [float(row["val_loss"]) for row in history if row.get("val_chamfer_mm") is not None]
    if len(losses) < 2 * window:
        return None
    before = sum(losses[-2 * window : -window]) / window
    last = sum(losses[-window:]) / window
    return (before - last) / before if before > 0 else None


def _plateau_verdict(history: Sequence[Mapping[str, Any]]) -> str | None:
    evaluations = sum(1 for row in history if row.get("val_chamfer_mm") is not None)
    if evaluations == 0:
        return None
    if evaluations < 2 * PLATEAU_WINDOW:
        return (
            f"{evaluations} val evaluations: too few to tell a plateau (the rule compares the mean of the last "
            f"{PLATEAU_WINDOW} with the {PLATEAU_WINDOW} before)"
        )
    gain = trend_gain(history)
    if gain is None:
        return None
    rule = f"mean of the last {PLATEAU_WINDOW} val evaluations against the {PLATEAU_WINDOW} before"
    if gain < 0:
        return f"val loss rose {100 * -gain:.1f}% ({rule}): a plateau, or past its best (best.pt keeps the lowest)"
    verdict = "a plateau" if gain < PLATEAU_GAIN else "still learning"
    return f"val loss improved {100 * gain:.1f}% ({rule}): {verdict} (under 2% is one)"


def summary_lines(run: Mapping[str, Any], folder: Path) -> list[str]:
    """What ``train`` prints: one line per evaluation, then the run's size and its best checkpoint."""
    lines = []
    for record in run["history"]:
        budget = ", budget reached" if record["stopped_by_budget"] else ""
        where = f"step {record['step']:>6}" if "step" in record else f"epoch {record['epoch']:>3}"
        train = "-" if record["train_loss"] is None else f"{record['train_loss']:.4f}"
        lines.append(
            f"  {where}: train {train}, val {record['val_loss']:.4f} "
            f"({record['steps']} steps, {record['seconds']:.0f} s{budget})"
        )
    best = run["best"]
    chosen = "" if best is None else f"step {best['step']}" if "step" in best else f"epoch {best['epoch']}"
    by = "lowest val loss" if run.get("selection", "val") == "val" else "lowest train loss: the split has no val part"
    lines.append(
        f"{folder}: {run['model']['model']}, {run['parameters']['total']:,} weights "
        f"(KNN would store {run['knn_stored_floats']:,} floats); best.pt at {chosen or 'none'} ({by})"
    )
    verdict = _plateau_verdict(run["history"])
    if verdict is not None:
        lines.append("  " + verdict)
    return lines
