"""The plateau rule: the mean val loss of the last 5 evaluations against the mean of the 5 before."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from softprop_data.models.curves import curves_csv, curves_png, summary_lines, trend_gain


def rows(values: list[float], every: int = 100) -> list[dict[str, Any]]:
    return [
        {
            "step": every * (i + 1),
            "epoch": 1,
            "val_loss": value,
            "val_chamfer_mm": value * 100,
            "train_loss": 1.0,
            "steps": every,
            "seconds": 1.0,
            "stopped_by_budget": False,
        }
        for i, value in enumerate(values)
    ]


def run_of(history: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "history": history,
        "best": {"step": history[-1]["step"] if history else 0},
        "model": {"model": "deepsoro"},
        "parameters": {"total": 10},
        "knn_stored_floats": 20,
    }


def verdict(values: list[float]) -> str:
    return summary_lines(run_of(rows(values)), Path("run"))[-1]


def test_the_gain_compares_the_mean_of_the_last_five_evaluations_with_the_mean_of_the_five_before() -> None:
    earlier, later = [0.6, 0.5, 0.5, 0.4, 0.5], [0.45, 0.5, 0.4, 0.5, 0.45]  # means 0.5 and 0.46
    assert trend_gain(rows([9.0, 9.0, *earlier, *later])) == pytest.approx(0.08)  # rows before the ten: ignored


def test_a_swing_between_two_evaluations_does_not_decide_the_trend() -> None:
    # the old rule (best row of the last fifth against its start) read this 7.1%, still learning, from one low row
    values = [0.50, 0.52, 0.49, 0.51, 0.50, 0.51, 0.50, 0.49, 0.52, 0.455]
    assert trend_gain(rows(values)) == pytest.approx((2.52 - 2.475) / 2.52)
    assert "a plateau (under 2% is one)" in verdict(values)


def test_an_improvement_of_two_percent_or_more_is_still_learning() -> None:
    assert "improved 2.1% (mean of the last 5 val evaluations against the 5 before): still learning" in verdict(
        [1.0] * 5 + [0.979] * 5
    )
    assert "improved 1.9%" in verdict([1.0] * 5 + [0.981] * 5) and "a plateau" in verdict([1.0] * 5 + [0.981] * 5)


def test_a_rising_trend_is_a_plateau_and_says_it_rose() -> None:
    line = verdict([0.5] * 5 + [0.6] * 5)
    assert "val loss rose 20.0%" in line and "a plateau" in line
    assert trend_gain(rows([0.5] * 5 + [0.6] * 5)) == pytest.approx(-0.2)


def test_under_ten_val_evaluations_are_too_few_to_tell() -> None:
    assert trend_gain(rows([1.0, 0.5, 0.25, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1])) is None
    assert "9 val evaluations: too few to tell" in verdict([1.0, 0.5, 0.25, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1])


def test_without_a_val_part_the_rule_says_nothing() -> None:
    no_val = [{**row, "val_chamfer_mm": None} for row in rows([1.0] * 12)]
    assert trend_gain(no_val) is None
    assert summary_lines(run_of(no_val), Path("run"))[-1].startswith("run: deepsoro")


def test_no_loss_to_improve_on_tells_nothing() -> None:
    assert trend_gain(rows([0.0] * 10)) is None


def test_a_row_of_no_step_prints_and_draws_without_a_training_loss() -> None:
    history = rows([0.5, 0.4])
    history[0] = {**history[0], "step": 0, "train_loss": None, "steps": 0, "seconds": 0.0}
    assert "step      0: train -, val 0.5000" in summary_lines(run_of(history), Path("run"))[0]
    text = curves_csv(history, has_val=True)
    assert text.splitlines()[1].startswith("0,1,,0.5,")
    assert curves_png(text).startswith(b"\x89PNG")
