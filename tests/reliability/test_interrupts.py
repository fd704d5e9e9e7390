"""Ctrl-C in ``train`` and ``ablate``: the line printed says what stays on disk, and what it says is true.

Each case delivers real SIGINTs (``signal.raise_signal``) at one moment of a real run: a hook on the
function that runs at that moment raises the signal, then calls the function. The table gives, per
case, what the one last stderr line must say; the test then checks the disk agrees: a ``last.pt``
that the line says stands loads and ``--resume`` continues from it, run folders the line names exist
and the same command resumes them, and "nothing was written" leaves no output.
"""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import pytest
from reliability.refusal import run_cli

from softprop_data.models.checkpoint import load_checkpoint
from softprop_data.models.data import FrameDataset
from softprop_data.models.loop import StepLoop, TrainingInterrupted
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

LOOP = sys.modules["softprop_data.models.loop"]
TRAINING = sys.modules["softprop_data.models.train"]  # the package's own ``train`` shadows the module's name
ABLATION = sys.modules["softprop_data.models.ablate"]
TINY = ["--batch-size", "4", "--image-res", "16", "--latent", "8", "--points", "16"]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("interrupts")
    config = SimulationConfig("balloon", frames=12, sessions=2, image_size=(16, 16), depth_size=(32, 24), max_points=96)
    dataset = simulate(config, root / "data.h5")
    split = root / "split.json"
    write_manifest(make_split(dataset, "random", ratio=(2.0, 1.0), val_ratio=0.25, leakage=False), split)
    return {"dataset": dataset, "split": split}


@pytest.fixture(autouse=True)
def python_sigint_handler() -> Any:
    """SIGINT handled as in a Python process started from a terminal: pytest-xdist's workers ignore it."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


Hook = Callable[[pytest.MonkeyPatch], None]


def ctrl_c_when(owner: Any, name: str, condition: Callable[..., bool] = lambda *args, **kwargs: True) -> Hook:
    """A hook that sends SIGINT once, the first time ``owner.name`` is called with ``condition`` true."""

    def install(monkeypatch: pytest.MonkeyPatch) -> None:
        real, left = getattr(owner, name), [1]

        def hooked(*args: Any, **kwargs: Any) -> Any:
            if left[0] and condition(*args, **kwargs):
                left[0] = 0
                signal.raise_signal(signal.SIGINT)
            return real(*args, **kwargs)

        monkeypatch.setattr(owner, name, hooked)

    return install


FIRST_AT_STEP_2 = ctrl_c_when(StepLoop, "_train_step", lambda loop, batch: loop.step == 1)


class Case(NamedTuple):
    hooks: tuple[Hook, ...]
    says: tuple[str, ...]  # what the last stderr line must hold
    kept: str  # what the disk must show: "last.pt" (and --resume continues), "nothing", or run folders "a,b"


TRAIN_CASES = {
    "the first Ctrl-C, during step 2": Case(
        (FIRST_AT_STEP_2,), ("interrupted at step 2 of 6; last.pt holds it: continue with --resume",), "last.pt"
    ),
    "a second one, while the checkpoint the first asked for is written": Case(
        (
            FIRST_AT_STEP_2,
            ctrl_c_when(LOOP, "save_checkpoint", lambda path, state: path.name == "last.pt" and state["step"] == 2),
        ),
        ("interrupted at once; last.pt stands", "continue it with the same train command and --resume"),
        "last.pt",
    ),
    "a second one, while the data sets close": Case(
        (FIRST_AT_STEP_2, ctrl_c_when(FrameDataset, "close")),
        ("interrupted at once; last.pt stands", "--resume"),
        "last.pt",
    ),
    "a second one, while the stop is reported": Case(
        (FIRST_AT_STEP_2, ctrl_c_when(TrainingInterrupted, "__str__")),
        ("interrupted at step 2 of 6; last.pt holds it: continue with --resume",),
        "last.pt",
    ),
    "one before the first checkpoint": Case(
        (ctrl_c_when(TRAINING, "knn_stored_floats"),),
        ("interrupted at once, before the first checkpoint; nothing was written",),
        "nothing",
    ),
}

ABLATE_CASES = {
    "while the second setting trains": Case(
        (ctrl_c_when(StepLoop, "_train_step", lambda loop, batch: loop.run_dir.name == "latent-8"),),
        ("its run folders stay (image_res-16x16/, latent-8/)", "run the same ablate command again to resume them"),
        "image_res-16x16,latent-8",
    ),
    "while the first setting predicts": Case(
        (ctrl_c_when(ABLATION, "predict"),),
        ("its run folders stay (image_res-16x16/)", "to resume them", "or delete"),
        "image_res-16x16",
    ),
    "before any setting's run folder": Case(
        (ctrl_c_when(TRAINING, "knn_stored_floats"),), ("nothing was written",), "nothing"
    ),
}


def interrupted(args: list[str | Path], case: Case, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run ``args`` with the case's hooks; assert exit 130 and the line, and return it."""
    with monkeypatch.context() as patched:
        for hook in case.hooks:
            hook(patched)
        result = run_cli(args)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is given back
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 130, (result.exit_code, result.stderr)
    assert lines and "Traceback" not in result.stderr
    for text in case.says:
        assert text in lines[-1], f"{text!r} is not in {lines[-1]!r}"
    assert "nothing was written" not in lines[-1] or case.kept == "nothing"
    return lines[-1]


@pytest.mark.slow
@pytest.mark.parametrize("case", TRAIN_CASES.values(), ids=TRAIN_CASES.keys())
def test_a_ctrl_c_during_train_says_what_the_run_folder_keeps_and_it_does(
    data: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: Case
) -> None:
    run = tmp_path / "run"
    args: list[str | Path] = ["train", data["dataset"], "--split", data["split"], "-o", run, "--steps", "6", *TINY]
    line = interrupted([*args, "--checkpoint-every", "1"], case, monkeypatch)
    assert line.startswith(f"{run}: ")
    if case.kept == "nothing":
        assert not run.exists()
        return
    stopped_at = load_checkpoint(run / "last.pt")["step"]
    assert stopped_at in (1, 2)  # step 1's checkpoint, or step 2's when the first Ctrl-C saved it whole
    resumed = run_cli([*args, "--checkpoint-every", "1", "--resume", "--json"])
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["step"] == 6 and load_checkpoint(run / "last.pt")["step"] == 6


@pytest.mark.slow
@pytest.mark.parametrize("case", ABLATE_CASES.values(), ids=ABLATE_CASES.keys())
def test_a_ctrl_c_during_ablate_names_the_run_folders_that_stay_and_a_rerun_resumes_them(
    data: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: Case
) -> None:
    out = tmp_path / "ablate"
    args: list[str | Path] = ["ablate", data["dataset"], "--split", data["split"], "-o", out, "--steps", "2"]
    args += [*TINY[:2], "--image-res", "16", "--latent", "8", "--points", "16", "--predict-points", "8"]
    line = interrupted(args, case, monkeypatch)
    assert line.startswith(f"{out}: ")
    if case.kept == "nothing":
        assert not out.exists() or not any(out.iterdir())
        return
    assert sorted(path.name for path in out.iterdir()) == case.kept.split(",")
    again = run_cli([*args, "--json"])
    assert again.exit_code == 0, again.output
    assert [row["steps"] for row in json.loads(again.stdout)] == [2, 2]  # the rerun finishes both settings
