"""The output folder of ``score``: ``results.json``, ``per_frame.csv`` and two plots, all or nothing.

The folder is written under a temporary name and renamed at the end, so a refused or failed
run leaves nothing behind. Of concurrent runs into one new folder, the first to finish wins and
the others are refused with one line (``OutputError``), leaving no partial folder.
"""

from __future__ import annotations

import csv
import dataclasses
import shutil
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from softprop_data._atomic import refuse_same_file, replace_into, temporary_sibling
from softprop_data.errors import OutputExistsError
from softprop_data.scoring.errors import SubmissionError
from softprop_data.scoring.results import ScoreResults
from softprop_data.scoring.rows import FrameRow
from softprop_data.textio import dumps_strict

__all__ = ["PLOTS", "check_output", "refuse_used_output", "write_output"]

PLOTS = ("hausdorff_histogram.png", "hausdorff_by_session.png")


def refuse_used_output(destination: Path) -> None:
    if destination.exists() and not destination.is_dir():
        raise OutputExistsError(f"{destination} is a file; give a new or empty folder for the results")
    if destination.exists() and any(destination.iterdir()):
        raise SubmissionError(f"{destination}: exists and is not empty; choose a new output folder")


def check_output(destination: Path, inputs: Sequence[Path | None]) -> None:
    """Refuse, before any scoring, an output folder that is an input, is in use or cannot be written."""
    refuse_same_file(destination, inputs)
    refuse_used_output(destination)
    temporary_sibling(destination)  # refuses a folder that is a file or read-only


def write_output(destination: Path, results: ScoreResults, rows: Sequence[FrameRow]) -> ScoreResults:
    """Write the folder; the results returned name its plots."""
    refuse_used_output(destination)
    temporary = temporary_sibling(destination)
    try:
        temporary.mkdir(parents=True)
        # the plots draw on a thread while the JSON and the CSV are written (matplotlib's object API, no pyplot)
        with ThreadPoolExecutor(1, thread_name_prefix="softprop-plots") as pool:
            drawing = pool.submit(_plots, rows, temporary)
            results = dataclasses.replace(results, plots=PLOTS)
            text = dumps_strict(results.to_dict(), indent=2, sort_keys=True) + "\n"
            (temporary / "results.json").write_text(text, encoding="utf-8")
            _write_csv(temporary / "per_frame.csv", rows)
            drawing.result()
        replace_into(temporary, destination)  # onto an empty folder too; a non-empty one is refused
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return results


def _write_csv(path: Path, rows: Sequence[FrameRow]) -> None:
    """``per_frame.csv``: a column per key of any row, in first-seen order; empty where a row lacks it."""
    columns = [row.columns() for row in rows]
    names = list(dict.fromkeys(key for row in columns for key in row))
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(names)
        writer.writerows([[row.get(name, "") for name in names] for row in columns])


def _plots(rows: Sequence[FrameRow], folder: Path) -> None:
    from matplotlib.figure import Figure

    values = [row.scores["hausdorff_mm"] for row in rows]
    figure = Figure(figsize=(6, 4))
    axes = figure.subplots()
    axes.hist(values, bins=40, color="#4477aa")
    axes.set_xlabel("symmetric Hausdorff distance per frame (mm)")
    axes.set_ylabel("frames")
    figure.tight_layout()
    figure.savefig(folder / PLOTS[0], dpi=100)
    sessions = sorted({row.session_id for row in rows})
    figure = Figure(figsize=(6, 4))
    axes = figure.subplots()
    axes.boxplot(
        [[row.scores["hausdorff_mm"] for row in rows if row.session_id == s] for s in sessions], tick_labels=sessions
    )
    axes.set_xlabel("session")
    axes.set_ylabel("Hausdorff (mm)")
    figure.tight_layout()
    figure.savefig(folder / PLOTS[1], dpi=100)
