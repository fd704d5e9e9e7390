"""benchmarks/fig5_decoders.py: three runs at equal steps, their CSV and figure, reruns that change nothing."""

from __future__ import annotations

import csv
import importlib.util
import io
import re
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np
import pytest

from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "fig5_decoders.py"


@pytest.fixture(scope="module")
def fig5() -> ModuleType:
    spec = importlib.util.spec_from_file_location("fig5_decoders", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["fig5_decoders"] = module
    spec.loader.exec_module(module)
    return module


def fake_run(losses: list[float], val: bool = True) -> dict[str, Any]:
    rows = [
        {"step": 10 * (i + 1), "train_loss": loss, "val_loss": 1.1 * loss, "val_chamfer_mm": 100 * loss}
        for i, loss in enumerate(losses)
    ]
    return {"history": rows, "selection": "val" if val else "train"}


def test_the_csv_has_one_row_per_run_and_evaluation_and_the_figure_is_deterministic(fig5: ModuleType) -> None:
    runs = [
        ("foldingnet-grid", "foldingnet", "grid", fake_run([0.5, 0.3, 0.2])),
        ("deepsoro-grid", "deepsoro", "grid", fake_run([0.4, 0.2, 0.1])),
        ("deepsoro-body", "deepsoro", "body", fake_run([0.3, 0.1, 0.05], val=False)),
    ]
    text = fig5.curves_csv(runs)
    rows = list(csv.DictReader(io.StringIO(text)))
    assert tuple(rows[0]) == fig5.COLUMNS and len(rows) == 9
    assert [row["run"] for row in rows[::3]] == ["foldingnet-grid", "deepsoro-grid", "deepsoro-body"]
    assert rows[2]["train_loss"] == "0.2" and rows[2]["val_loss"] == "0.22" and rows[-1]["val_loss"] == ""
    series = fig5.read_series(text)
    assert series["deepsoro-grid"]["train"] == [(10.0, 0.4), (20.0, 0.2), (30.0, 0.1)]
    assert series["deepsoro-body"]["val"] == []
    png = fig5.curves_png(text, "caption")
    assert png == fig5.curves_png(text, "caption")
    image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
    width, height = fig5.PANEL_SIZE
    assert image.shape == (height + 28, 2 * width, 3)
    for colour in fig5.COLOURS.values():  # each run's curve is drawn
        assert np.any(np.all(image == np.array(colour, dtype=np.uint8), axis=2))


def test_replot_redraws_the_png_from_the_csv_without_training(
    fig5: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_training(*args: object) -> None:
        raise AssertionError("--replot trained")

    monkeypatch.setattr(fig5, "build_data", no_training)
    monkeypatch.setattr(fig5, "train_run", no_training)
    output = tmp_path / "fig5"
    text = fig5.curves_csv([("deepsoro-grid", "deepsoro", "grid", fake_run([0.4, 0.2, 0.1]))])
    output.with_suffix(".csv").write_text(text)
    assert fig5.main(["--replot", "--output", str(output)]) == 0
    caption = fig5.caption(fig5.parse_args([]), 30)  # the CSV's last step
    assert output.with_suffix(".png").read_bytes() == fig5.curves_png(text, caption)
    assert output.with_suffix(".csv").read_text() == text
    missing = tmp_path / "none"
    with pytest.raises(SystemExit, match=re.escape(f"{missing.with_suffix('.csv')}: not found")):
        fig5.main(["--replot", "--output", str(missing)])
    assert not missing.with_suffix(".png").exists()


def test_the_script_trains_three_runs_at_equal_steps_and_a_rerun_changes_nothing(
    fig5: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = SimulationConfig(
        "balloon", frames=12, sessions=2, image_size=(16, 16), depth_size=(48, 36), max_points=256
    )
    dataset = simulate(config, tmp_path / "tiny.h5")
    split = tmp_path / "split.json"
    write_manifest(make_split(dataset, "session", test_sessions=["s02"], leakage=False), split)
    monkeypatch.setattr(fig5, "build_data", lambda work, scale: (dataset, split))
    output, work = tmp_path / "out" / "fig5", tmp_path / "work"
    arguments = ["--steps", "2", "--eval-every", "1", "--work", str(work), "--output", str(output)]
    assert fig5.main(arguments) == 0
    text, png = output.with_suffix(".csv").read_text(), output.with_suffix(".png").read_bytes()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [(row["run"], row["step"]) for row in rows] == [
        (name, str(step)) for name, _, _ in fig5.RUNS for step in (1, 2)
    ]
    assert {(row["model"], row["prototype"]) for row in rows} == {(m, p) for _, m, p in fig5.RUNS}
    assert fig5.main(arguments) == 0  # finished runs: nothing trained, the same bytes
    assert output.with_suffix(".csv").read_text() == text and output.with_suffix(".png").read_bytes() == png
    with pytest.raises(SystemExit, match="other options"):
        fig5.main([*arguments[:2], "--eval-every", "2", *arguments[4:]])
