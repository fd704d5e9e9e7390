"""A pyplot-free matplotlib figure on the Agg canvas, saved atomically."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from softprop_data._atomic import atomic_destination, check_output_folder, refuse_existing_file, refuse_same_file
from softprop_data.figures.errors import FigureError

__all__ = ["FORMATS", "check_destination", "figure_format", "new_figure", "save_figure"]

FORMATS = ("png", "pdf", "svg")


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure on its own Agg canvas: no pyplot state, so figures can be drawn from any thread."""
    figure = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def check_destination(path: Path, overwrite: bool, inputs: Iterable[Path | None] = ()) -> str:
    """The image format of a new figure at ``path``; an existing file is refused unless ``overwrite``.

    A ``path`` that is one of the figure's ``inputs`` is refused even with ``overwrite``.
    """
    refuse_same_file(path, inputs, inside=False)
    refuse_existing_file(path, overwrite)
    check_output_folder(path)
    return figure_format(path)


def figure_format(path: Path) -> str:
    """The image format named by the file's suffix."""
    kind = path.suffix.lower().lstrip(".")
    if kind not in FORMATS:
        raise FigureError(f"{path}: unknown figure type {path.suffix or '(none)'!r}; name a .png, .pdf or .svg file")
    return kind


def save_figure(figure: Figure, path: Path, dpi: int = 100) -> Path:
    """Write the figure to ``path`` (its suffix gives the format) through a temporary file."""
    kind = figure_format(path)
    with atomic_destination(path) as temporary:
        figure.savefig(temporary, format=kind, dpi=dpi)
    return path
