"""Today's defaults train as they did when the golden was made: new model options change no default's numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import torch
from training_golden import CASES, COMMON, PRESET, SCALE, cpu_model, make_data, run_case

GOLDEN = json.loads((Path(__file__).parents[1] / "data" / "training-golden.json").read_text())


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return make_data(tmp_path_factory.mktemp("training-golden"))


def test_the_golden_pins_the_cases_and_options_it_was_made_with() -> None:
    assert (GOLDEN["preset"], GOLDEN["scale"], GOLDEN["common"]) == (PRESET, SCALE, json.loads(json.dumps(COMMON)))
    assert set(GOLDEN["cases"]) == set(CASES)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_default_options_train_the_golden_losses_and_weights(
    data: tuple[Path, Path], tmp_path: Path, case: str
) -> None:
    got: dict[str, Any] = run_case(*data, tmp_path / case, CASES[case])
    want = GOLDEN["cases"][case]
    assert [row["step"] for row in got["history"]] == [row["step"] for row in want["history"]]
    for got_row, want_row in zip(got["history"], want["history"], strict=True):
        for key in ("train_loss", "val_loss"):
            assert math.isclose(got_row[key], want_row[key], rel_tol=1e-4), (case, got_row, want_row)
    if (cpu_model(), torch.__version__) == (GOLDEN["cpu"], GOLDEN["torch"]):
        assert got["weights_sha256"] == want["weights_sha256"]
