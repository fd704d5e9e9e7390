"""``plot_bench``: the paper's Table II as a plot, prediction rate against predicted points."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from softprop_data.figures._canvas import check_destination, new_figure, save_figure
from softprop_data.figures.errors import FigureError

__all__ = ["plot_bench"]

_LOG_SPAN = 20.0  # rates spanning more than this factor get a log axis, or the slow series lies flat


def plot_bench(
    table: Sequence[Mapping[str, Any]],
    path: str | os.PathLike[str],
    *,
    title: str = "Prediction rate against predicted points",
    overwrite: bool = False,
) -> Path:
    """Plot rows ``{"points": int, "hz": float, ...}`` to ``path``, one line per ``device`` (or ``label``).

    An existing ``path`` is refused unless ``overwrite``.
    """
    destination = Path(path)
    check_destination(destination, overwrite)
    series = _series(table, destination)
    figure = new_figure(7.0, 4.5)
    axis = figure.add_subplot()
    for name, points in series.items():
        xs, ys = zip(*sorted(points), strict=True)
        axis.plot(xs, ys, marker="o", label=name)
        for x, y in zip(xs, ys, strict=True):
            axis.annotate(f"{y:,.0f}", (x, y), textcoords="offset points", xytext=(0, 6), ha="center", fontsize=8)
    rates = [hz for points in series.values() for _, hz in points]
    if max(rates) / min(rates) > _LOG_SPAN:
        axis.set_yscale("log")
        axis.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:,.0f}"))
        axis.yaxis.set_minor_formatter(NullFormatter())
    axis.margins(x=0.08, y=0.15)
    axis.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:,.0f}"))
    axis.set_xlabel("predicted points per frame")
    axis.set_ylabel("prediction rate (Hz, frames per second)")
    axis.set_title(title)
    axis.grid(True, alpha=0.3)
    if len(series) > 1 or next(iter(series)) != "":
        axis.legend(fontsize=9)
    return save_figure(figure, destination)


def _series(table: Sequence[Mapping[str, Any]], destination: Path) -> dict[str, list[tuple[int, float]]]:
    if not table:
        raise FigureError(f"{destination}: the bench table is empty; give rows like {{'points': 10000, 'hz': 430}}")
    series: dict[str, list[tuple[int, float]]] = {}
    for number, row in enumerate(table):
        try:
            points, hz = int(row["points"]), float(row["hz"])
        except (KeyError, TypeError, ValueError):
            raise FigureError(
                f"{destination}: bench row {number} is {dict(row)!r}; each row needs 'points' (int) and 'hz' (float)"
            ) from None
        if points <= 0 or not (math.isfinite(hz) and hz > 0):
            raise FigureError(f"{destination}: bench row {number} has points {points}, hz {hz}; both must be > 0")
        name = str(row.get("device", row.get("label", "")))
        series.setdefault(name, []).append((points, hz))
    return series
