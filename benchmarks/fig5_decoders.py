"""The paper's Fig. 5 at equal steps: the original FoldingNet decoder against the improved one.

The paper (Fig. 5): "the modified decoder learns faster" than the original FoldingNet on the same
training set, with 0.5 M weights against 1.1 M; and a prototype close to the body's shape
"can accelerate the convergence of the training". Three runs, the same data, seed, batches and
steps, differing only in the decoder and the prototype:

- ``foldingnet-grid``: the original FoldingNet decoder (``--model foldingnet``) on the grid;
- ``deepsoro-grid``: the improved decoder (``--model deepsoro --prototype grid``);
- ``deepsoro-body``: the improved decoder on the body's rest mesh (``--prototype body``).

Data (built once under ``--work``, default build/fig5/): ``softprop-data simulate --preset
balloon-v2 --scale 0.15`` and its official split (``split --preset balloon-v2``, which has a val
part). Training: ``softprop_data.models.train`` with ``TrainConfig`` at the paper's Adam 1e-4,
batch 16, 32x32 images, 1,024 points per view, seed 0, ``--steps`` steps, validated every
``--eval-every`` steps, on the CPU with ``--threads`` torch threads (the thread count changes the
bits: docs/models.md, "Reproducibility"). A run folder already holding the same run is resumed
(exactly; a finished one trains nothing), one holding another is refused.

Writes ``OUTPUT.csv`` (one row per run and evaluation: run, model, prototype, step, train_loss,
val_loss, val_chamfer_mm; no wall times, so the same seed and steps give the same bytes on the same
platform) and ``OUTPUT.png`` (train and val loss against steps, log scale, drawn with numpy and
OpenCV from the CSV's numbers by ``softprop_data.models.curves.loss_panel``). Timings go to stdout.

    .venv/bin/python benchmarks/fig5_decoders.py [--steps 180] [--eval-every 10] [--output docs/images/fig5-decoders]

To redraw ``OUTPUT.png`` from the ``OUTPUT.csv`` already written, training nothing (after a change
to the drawing, say), add ``--replot``; the caption takes its steps from the CSV, and ``--scale``,
``--seed`` and ``--threads`` from the command line (their defaults are those of the committed figure):

    .venv/bin/python benchmarks/fig5_decoders.py --replot [--output docs/images/fig5-decoders]
"""

from __future__ import annotations

import argparse
import csv
import io
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import atomic_destination
from softprop_data.models.curves import loss_panel

ROOT = Path(__file__).resolve().parent.parent
PRESET = "balloon-v2"
RUNS = (
    ("foldingnet-grid", "foldingnet", "grid"),
    ("deepsoro-grid", "deepsoro", "grid"),
    ("deepsoro-body", "deepsoro", "body"),
)
COLUMNS = ("run", "model", "prototype", "step", "train_loss", "val_loss", "val_chamfer_mm")
LABELS = {
    "foldingnet-grid": "original FoldingNet, grid",
    "deepsoro-grid": "improved decoder, grid",
    "deepsoro-body": "improved decoder, body prototype",
}
COLOURS = {"foldingnet-grid": (40, 39, 214), "deepsoro-grid": (180, 119, 31), "deepsoro-body": (44, 160, 44)}  # BGR

PANEL_SIZE = (560, 420)  # width, height of each panel
_INK = (40, 40, 40)
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def cli() -> list[str]:
    """The ``softprop-data`` command beside this Python (the venv's)."""
    command = Path(sys.executable).with_name("softprop-data")
    if not command.exists():
        raise SystemExit(f"{command}: not found; run `make test` first (it builds .venv)")
    return [str(command)]


def build_data(work: Path, scale: float) -> tuple[Path, Path]:
    """The simulated balloon-v2 at ``scale`` and its official split, made once."""
    work.mkdir(parents=True, exist_ok=True)
    dataset, split = work / f"{PRESET}-{scale:g}.h5", work / f"{PRESET}-{scale:g}.split.json"
    if not dataset.exists():
        print(f"simulating {PRESET} at scale {scale:g} into {dataset}", flush=True)
        start = time.perf_counter()
        # simulate writes its file atomically: an interrupted one leaves none, and the next call starts again
        subprocess.run(
            [*cli(), "simulate", "--preset", PRESET, "--scale", f"{scale:g}", "-o", str(dataset)], check=True
        )
        print(f"  {time.perf_counter() - start:.0f} s", flush=True)
    if not split.exists():
        subprocess.run([*cli(), "split", str(dataset), "--preset", PRESET, "-o", str(split)], check=True)
    return dataset, split


def train_run(dataset: Path, split: Path, run_dir: Path, config: Any) -> tuple[dict[str, Any], float, int]:
    """Train (or resume) one run; its description, the seconds and the steps trained in this call."""
    from softprop_data.models.checkpoint import RUN_FILE, read_run
    from softprop_data.models.train import Progress, TrainConfig, train

    resume = (run_dir / RUN_FILE).exists()
    before = 0
    if resume:
        stored = read_run(run_dir)
        if TrainConfig.from_dict(stored["train"]) != config:
            raise SystemExit(f"{run_dir}: holds a run with other options; remove it or choose another --work")
        before = int(stored.get("step", 0))

    def progress(state: Progress) -> None:
        if state.step % 25 == 0 or state.step == state.steps:
            print(f"    step {state.step}/{state.steps}: loss {state.loss:.4f}", flush=True)

    start = time.perf_counter()
    run = train(dataset, split, run_dir, config, resume=resume, progress=progress)
    return dict(run), time.perf_counter() - start, int(run["step"]) - before


def _number(value: float | None) -> str:
    return "" if value is None else format(float(value), ".9g")


def curves_csv(runs: Sequence[tuple[str, str, str, dict[str, Any]]]) -> str:
    """The CSV text: one row per run and history row (no wall times: the same run gives the same text)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for name, model, prototype, run in runs:
        has_val = run.get("selection", "val") == "val"
        for row in run["history"]:
            val = row["val_loss"] if has_val else None
            chamfer = row["val_chamfer_mm"] if has_val else None
            writer.writerow(
                [name, model, prototype, row["step"], _number(row["train_loss"]), _number(val), _number(chamfer)]
            )
    return out.getvalue()


def read_series(text: str) -> dict[str, dict[str, list[tuple[float, float]]]]:
    """{run: {"train": [(step, loss)], "val": [(step, loss)]}} from the CSV text."""
    series: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for row in csv.DictReader(io.StringIO(text)):
        entry = series.setdefault(row["run"], {"train": [], "val": []})
        entry["train"].append((float(row["step"]), float(row["train_loss"])))
        if row["val_loss"]:
            entry["val"].append((float(row["step"]), float(row["val_loss"])))
    return series


def _panel(title: str, curves: dict[str, list[tuple[float, float]]]) -> npt.NDArray[np.uint8]:
    """One panel: each run's curve under its label and in its colour, in the order of RUNS."""
    names = [name for name in LABELS if name in curves]
    return loss_panel(
        {LABELS[name]: curves[name] for name in names},
        {LABELS[name]: COLOURS[name] for name in names},
        size=PANEL_SIZE,
        title=title,
        fine_ticks=True,
        margin=0.04,
    )


def curves_png(text: str, caption: str) -> bytes:
    """Two panels, training loss and val loss against steps (log y), one curve per run; then a caption."""
    import cv2

    series = read_series(text)
    panels = [
        _panel("training loss, log scale (mean since the previous point)", {k: v["train"] for k, v in series.items()})
    ]
    if any(entry["val"] for entry in series.values()):
        panels.append(
            _panel("val loss, log scale", {name: entry["val"] for name, entry in series.items() if entry["val"]})
        )
    image = np.concatenate(panels, axis=1)
    footer = np.full((28, image.shape[1], 3), 255, dtype=np.uint8)
    cv2.putText(footer, caption, (8, 18), _FONT, 0.42, _INK, 1, cv2.LINE_AA)
    ok, encoded = cv2.imencode(".png", np.concatenate([image, footer], axis=0))
    if not ok:  # pragma: no cover
        raise RuntimeError("OpenCV could not encode the figure")
    return bytes(encoded.tobytes())


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=180, help="optimizer steps per run (the same for all three)")
    parser.add_argument("--eval-every", type=int, default=10, help="validate every N steps")
    parser.add_argument("--scale", type=float, default=0.15, help="the share of balloon-v2's frames")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (keep it for a bit-exact rerun)")
    parser.add_argument("--work", type=Path, default=ROOT / "build" / "fig5")
    parser.add_argument("--output", type=Path, default=ROOT / "docs" / "images" / "fig5-decoders")
    parser.add_argument("--only", nargs="*", choices=[name for name, _, _ in RUNS], help="train only these runs")
    parser.add_argument("--replot", action="store_true", help="redraw OUTPUT.png from OUTPUT.csv, training nothing")
    return parser.parse_args(argv)


def train_all(args: argparse.Namespace) -> tuple[str, list[str]]:
    """Train (or resume) the chosen runs; the CSV text and one timing line per run."""
    import torch

    from softprop_data.models.train import TrainConfig

    torch.set_num_threads(args.threads)
    dataset, split = build_data(args.work, args.scale)
    done: list[tuple[str, str, str, dict[str, Any]]] = []
    timings: list[str] = []
    for name, model, prototype in RUNS:
        if args.only and name not in args.only:
            continue
        config = TrainConfig(
            model=model,
            prototype=prototype,
            steps=args.steps,
            eval_every=args.eval_every,
            batch_size=16,
            learning_rate=1e-4,
            image_size=(32, 32),
            points=1024,
            seed=args.seed,
            workers=0,
            device="cpu",
        )
        run_dir = args.work / "runs" / f"{name}-{args.steps}-seed{args.seed}"
        print(f"{name}: {model} decoder, {prototype} prototype, {args.steps} steps into {run_dir}", flush=True)
        run, seconds, trained = train_run(dataset, split, run_dir, config)
        per_step = f"{seconds / trained:.3f} s/step, incl. validation" if trained else "finished: nothing left to train"
        last = run["history"][-1]
        line = (
            f"  {name}: {trained} steps in {seconds:.0f} s ({per_step}); "
            f"final train {last['train_loss']:.5f}, val {last['val_loss']:.5f}, "
            f"{run['parameters']['decoder_per_view']:,} decoder weights"
        )
        print(line, flush=True)
        timings.append(line)
        done.append((name, model, prototype, run))
    return curves_csv(done), timings


def caption(args: argparse.Namespace, steps: int) -> str:
    return (
        f"{PRESET} x{args.scale:g} (official split), 32x32 images, 1024 points, batch 16, Adam 1e-4, "
        f"seed {args.seed}, {steps} steps each, CPU, {args.threads} threads"
    )


def write_png(output: Path, text: str, caption: str) -> Path:
    destination = output.with_suffix(".png")
    with atomic_destination(destination) as temporary:
        temporary.write_bytes(curves_png(text, caption))
    return destination


def replot(args: argparse.Namespace) -> Path:
    """Redraw OUTPUT.png from OUTPUT.csv, with the CSV's last step as the caption's steps; the PNG's path."""
    source = args.output.with_suffix(".csv")
    if not source.is_file():
        raise SystemExit(f"{source}: not found; --replot redraws the figure from the CSV that a training run wrote")
    text = source.read_text(encoding="utf-8")
    steps = max((int(row["step"]) for row in csv.DictReader(io.StringIO(text))), default=0)
    return write_png(args.output, text, caption(args, steps))


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.replot:
        print(f"wrote {replot(args)}")
        return 0
    text, timings = train_all(args)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with atomic_destination(args.output.with_suffix(".csv")) as temporary:
        temporary.write_text(text, encoding="utf-8")
    png = write_png(args.output, text, caption(args, args.steps))
    print("\n".join(["", *timings, f"wrote {args.output.with_suffix('.csv')} and {png}"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
