"""Counts bounded before any work: every option that sizes work, memory or output has a cap (``limits.CAPS``).

A value over its cap is one usage line naming the option and the cap (exit 2), before any input is read
(the inputs here are a text file and an empty folder, which every command would refuse as data) and
with nothing written. An output whose size follows from the options (``simulate``, its exports) is
estimated at the low end and refused when the free disk cannot hold it.
"""

from __future__ import annotations

import re
import shutil
from collections import namedtuple
from pathlib import Path

import click
import pytest
from reliability.refusal import refused

from softprop_data.cli import main
from softprop_data.limits import CAPS, MAX_LIST
from softprop_data.simulate import Simulation, SimulationConfig, SimulationError, simulate
from softprop_data.simulate.run import least_output_bytes

DOCS = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"
TRAIN = ["train", "{data}", "--split", "{data}", "-o", "{out}/run"]
ABLATE = ["ablate", "{data}", "--split", "{data}", "-o", "{out}/ablation"]
PREDICT = ["predict", "{folder}", "{data}", "--split", "{data}", "-o", "{out}/p.h5"]
SUBMIT = ["leaderboard", "submit", "{data}", "--split", "{data}", "--submission", "{data}", "--method", "m"]
SIMULATE = ["simulate", "--body", "balloon", "--sessions", "1", "-o", "{out}/s.h5"]

OVER_THE_CAP = {
    "simulate-frames": ([*SIMULATE, "--frames", "1000000000000"], "--frames", "1,000,000"),
    "simulate-sessions": ([*SIMULATE, "--sessions", "10001"], "--sessions", "10,000"),
    "simulate-image-size": ([*SIMULATE, "--image-size", "1000000"], "--image-size", "2,048"),
    "simulate-depth-width": ([*SIMULATE, "--depth-size", "100000x240"], "--depth-size", "2,048"),
    "simulate-depth-height": ([*SIMULATE, "--depth-size", "320x4096"], "--depth-size", "2,048"),
    "simulate-workers": ([*SIMULATE, "--workers", "257"], "--workers", "256"),
    "split-folds": (["split", "{data}", "-o", "{out}/s.json", "--folds", "1001"], "--folds", "1,000"),
    "split-fold": (["split", "{data}", "-o", "{out}/s.json", "--fold", "1000"], "--fold", "999"),
    "score-workers": (
        ["score", "{data}", "--split", "{data}", "--submission", "{data}", "-o", "{out}/r", "--workers", "1000"],
        "--workers",
        "256",
    ),
    "convert-workers": (["convert", "{folder}", "-o", "{out}/c.h5", "--workers", "300"], "--workers", "256"),
    "register-frames": (["register", "{folder}", "-o", "{out}/m.toml", "--frames", "100000"], "--frames", "1,000"),
    "baseline-dims": (
        ["baseline", "knn", "{data}", "--split", "{data}", "-o", "{out}/k.h5", "--dims", "100000"],
        "--dims",
        "8,192",
    ),
    "train-image-res": ([*TRAIN, "--image-res", "100000"], "--image-res", "4,096"),
    "train-latent": ([*TRAIN, "--latent", "1000000000000"], "--latent", "8,192"),
    "train-epochs": ([*TRAIN, "--epochs", "2000000"], "--epochs", "1,000,000"),
    "train-batch-size": ([*TRAIN, "--batch-size", "5000"], "--batch-size", "4,096"),
    "train-points": ([*TRAIN, "--points", "2000000"], "--points", "1,000,000"),
    "train-steps": ([*TRAIN, "--steps", "10000000000"], "--steps", "1,000,000,000"),
    "train-eval-every": ([*TRAIN, "--eval-every", "10000000000"], "--eval-every", "1,000,000,000"),
    "train-checkpoint-every": ([*TRAIN, "--checkpoint-every", "10000000000"], "--checkpoint-every", "1,000,000,000"),
    "train-workers": ([*TRAIN, "--workers", "257"], "--workers", "256"),
    "train-budget": ([*TRAIN, "--budget", "1e300"], "--budget", "10,000,000"),
    "train-lr": ([*TRAIN, "--lr", "11"], "--lr", "10"),
    "predict-points": ([*PREDICT, "--points", "2000000"], "--points", "1,000,000"),
    "predict-batch-size": ([*PREDICT, "--batch-size", "5000"], "--batch-size", "4,096"),
    "bench-points": (["bench", "{folder}", "--points", "16,2000000"], "--points", "1,000,000"),
    "bench-many-points": (["bench", "{folder}", "--points", ",".join(["16"] * 65)], "--points", str(MAX_LIST)),
    "bench-seconds": (["bench", "{folder}", "--seconds", "1e9"], "--seconds", "3,600"),
    "ablate-image-res": ([*ABLATE, "--image-res", "16,100000"], "--image-res", "4,096"),
    "ablate-latent": ([*ABLATE, "--latent", "32,100000"], "--latent", "8,192"),
    "ablate-predict-points": ([*ABLATE, "--predict-points", "2000000"], "--predict-points", "1,000,000"),
    "ablate-steps": ([*ABLATE, "--steps", "10000000000"], "--steps", "1,000,000,000"),
    "leaderboard-submit-workers": (
        [*SUBMIT, "--store", "{out}/lb.sqlite", "--workers", "257"],
        "--workers",
        "256",
    ),
}
"""Every capped option of every command: its arguments, the option and the cap the message names."""

UNCAPPED = {
    ("simulate", "seed"): "a seed sizes nothing",
    ("simulate", "scale"): "a share in (0, 1]: it only shrinks a preset",
    ("simulate", "views"): "1 or 2",
    ("simulate", "fov_deg"): "an angle in [30, 170]",
    ("split", "seed"): "a seed sizes nothing",
    ("split", "val_ratio"): "a share in [0, 1)",
    ("split", "block_s"): "a block length: blocks are never more than the frames",
    ("split", "gap_ms"): "a distance in time: it drops frames, it adds none",
    ("train", "seed"): "a seed sizes nothing (held to 64 bits by TrainConfig.check)",
    ("ablate", "seed"): "a seed sizes nothing (held to 64 bits by TrainConfig.check)",
    ("convert", "body_size_mm"): "a length, at most 1e6",
    ("convert", "tolerance_ms"): "a time, at most ten minutes",
    ("register", "max_distance_mm"): "a distance: ICP's work follows the frames and points, not it",
    ("register", "min_fitness"): "a share in [0, 1]",
    ("leaderboard mark-reference", "entry_ids"): "store row ids: they choose entries, they size nothing",
}
"""The numeric options without a cap of their own, each with why it sizes no work, memory or output."""


@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, Path]:
    data = tmp_path / "not-data.h5"
    data.write_text("not a dataset\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "out").mkdir()
    return {"data": data, "folder": tmp_path / "empty", "out": tmp_path / "out"}


@pytest.mark.parametrize("case", OVER_THE_CAP)
def test_every_option_over_its_cap_is_one_usage_line_naming_the_option_and_the_cap_before_any_work(
    case: str, inputs: dict[str, Path]
) -> None:
    template, option, cap = OVER_THE_CAP[case]
    args = [part.format(**inputs) for part in template]
    line = refused(args, exit_code=2, names=[option, "over the cap of", cap], inputs=[inputs["data"]])
    assert "docs/reliability.md" in line
    assert not any(inputs["out"].iterdir()), "something was written"


def _numeric_options() -> dict[tuple[str, str], click.Parameter]:
    found = {}
    commands = [(name, command) for name, command in main.commands.items()]
    while commands:
        name, command = commands.pop()
        if isinstance(command, click.Group):
            commands += [(f"{name} {sub}", subcommand) for sub, subcommand in command.commands.items()]
            continue
        for param in command.params:
            if isinstance(param.type, click.types._NumberParamTypeBase):  # click's number types
                found[(name, param.name or "")] = param
    return found


def test_every_numeric_option_has_a_cap_or_a_reason_why_it_sizes_nothing() -> None:
    from softprop_data.commands.checked import capped

    capped_kinds = (type(capped("frames")), type(capped("learning_rate")))
    uncapped = {key for key, param in _numeric_options().items() if not isinstance(param.type, capped_kinds)}
    assert uncapped == set(UNCAPPED), "give the option a cap in softprop_data/limits.py, or a reason here"


def test_docs_list_every_cap_with_its_range() -> None:
    text = DOCS.read_text(encoding="utf-8")
    section = text[text.index("## Caps") :]
    for name in CAPS:
        assert re.search(rf"\| `{name}` \|", section), f"docs/reliability.md does not list the cap {name}"


def test_the_library_holds_a_simulation_to_the_same_caps() -> None:
    for options, named in (
        ({"frames": 10**12, "sessions": 1}, "frames 1000000000000 is over the cap of 1,000,000"),
        ({"image_size": (10**6, 10**6)}, "image_size 1000000 is over the cap of 2,048"),
        ({"depth_size": (320, 10**5)}, "depth_size 100000 is over the cap of 2,048"),
        ({"sessions": 20_000, "frames": 40_000}, "sessions 20000 is over the cap of 10,000"),
    ):
        with pytest.raises(SimulationError, match=named):
            Simulation(SimulationConfig("balloon", **options))  # type: ignore[arg-type]


# -- the output must fit the free disk -----------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["hdf5", "raw", "rosbag1", "rosbag2", "mcap", "lcm"])
def test_a_simulation_that_cannot_fit_the_free_disk_is_refused_before_any_work(
    fmt: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda path: real(path)._replace(free=10_000))
    output = tmp_path / ("sim.h5" if fmt == "hdf5" else "export")
    args = ["simulate", "--body", "toy", "--frames", "400", "--sessions", "1", "--format", fmt, "-o", output]
    line = refused(args, exit_code=1, names=[output, "needs at least", "9.8 KiB free", "--frames"], inputs=[])
    assert str(tmp_path) in line
    assert list(tmp_path.iterdir()) == []


Sized = namedtuple("Sized", "body fmt encoding")


@pytest.mark.parametrize(
    "sized",
    [
        Sized("finger", "hdf5", "raw"),
        Sized("balloon", "hdf5", "jpeg"),
        Sized("toy", "hdf5", "png"),
        Sized("finger", "raw", "raw"),
        Sized("toy", "rosbag1", "raw"),
    ],
    ids=lambda sized: "-".join(sized),
)
def test_the_size_estimate_is_below_what_a_simulation_writes(sized: Sized, tmp_path: Path) -> None:
    config = SimulationConfig(sized.body, frames=6, sessions=1, image_size=(16, 16), depth_size=(48, 36))
    written = simulate(config, tmp_path / "out", sized.fmt, image_encoding=sized.encoding)
    size = sum(path.stat().st_size for path in written.rglob("*") if path.is_file()) if written.is_dir() else 0
    size = size or written.stat().st_size
    assert 0 < least_output_bytes(Simulation(config), sized.fmt, sized.encoding) < size
