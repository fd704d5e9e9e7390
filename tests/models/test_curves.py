"""The plateau rule of the reference entries: the val loss's gain over the last fifth of the steps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from softprop_data.models.curves import last_fifth_gain, summary_lines


def rows(values: list[float], every: int = 100) -> list[dict[str, Any]]:
    return [
        {"step": every * (i + 1), "val_loss": value, "val_chamfer_mm": value * 100} for i, value in enumerate(values)
    ]


def test_the_gain_is_measured_from_the_last_row_before_the_last_fifth_to_the_best_row_after_it() -> None:
    # steps 100..1000: the cut is at step 800, whose val loss is 0.50; the best after it is 0.49
    history = rows([1.0, 0.8, 0.7, 0.6, 0.55, 0.52, 0.51, 0.50, 0.495, 0.49])
    assert last_fifth_gain(history) == pytest.approx(0.02)
    assert last_fifth_gain(rows([1.0, 0.5, 0.25, 0.125, 0.0625])) == pytest.approx(0.5)


def test_no_gain_is_claimed_without_a_val_part_or_with_too_few_rows() -> None:
    assert last_fifth_gain([]) is None and last_fifth_gain(rows([1.0])) is None
    no_val = [{**row, "val_chamfer_mm": None} for row in rows([1.0, 0.9, 0.8])]
    assert last_fifth_gain(no_val) is None


def test_train_says_whether_the_run_reached_a_plateau() -> None:
    run = {
        "history": [
            {**row, "train_loss": 1.0, "steps": 100, "seconds": 1.0, "stopped_by_budget": False, "epoch": 1}
            for row in rows([1.0, 0.9, 0.8, 0.79, 0.789])
        ],
        "best": {"step": 500},
        "model": {"model": "deepsoro"},
        "parameters": {"total": 10},
        "knn_stored_floats": 20,
    }
    assert "(a plateau: under 2% is one)" in summary_lines(run, Path("run"))[-1]
    run["history"][-1]["val_loss"] = 0.5
    assert "(still learning" in summary_lines(run, Path("run"))[-1]


def test_a_val_loss_that_rose_over_the_last_fifth_is_reported_as_rising_not_as_a_plateau() -> None:
    history = rows([1.0, 0.9, 0.5, 0.6, 0.7])
    assert last_fifth_gain(history) == pytest.approx(-1.0 / 6.0)  # from 0.6 at step 400 to 0.7 after it
    run = {
        "history": [
            {**row, "train_loss": 1.0, "steps": 100, "seconds": 1.0, "stopped_by_budget": False, "epoch": 1}
            for row in history
        ],
        "best": {"step": 300},
        "model": {"model": "deepsoro"},
        "parameters": {"total": 10},
        "knn_stored_floats": 20,
    }
    assert "val loss rose" in summary_lines(run, Path("run"))[-1]
    assert last_fifth_gain(rows([1.0, 0.0, 0.0])) is None  # no loss to improve on: nothing to tell
