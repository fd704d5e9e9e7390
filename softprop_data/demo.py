"""``softprop-data demo``: the whole paper on simulated bodies, stage by stage, under one folder.

1. simulate small versions of the toy-v3 (6 cameras riding their parts, free deformation) and
   balloon-v3 (1 camera, compliant, pressed by hands, fingertips and a tool) presets, with truth,
   and record short captures of the v1 bodies as a rig would: ROS2 bags, an LCM log and a raw
   capture folder;
2. convert the recordings back (with their sync reports), validate and summarise everything;
3. split each dataset by session (the preset's interp board: new sessions drawn like training, the
   paper's question) and the toy also at random, to show the leakage report's contrast;
4. fit the knn and rest baselines, train deepsoro for a fixed number of steps and predict;
5. score every submission, plain and occlusion-aware;
6. submit each to a leaderboard store in the folder and render its pages;
7. draw a frame (images, clouds, errors) and a Table II-style speed plot;
8. print the final table, with deepsoro's reduction against KNN stated as the paper states it.

A stage that finished (recorded in ``stages.json`` with its settings) is skipped on a rerun;
``overwrite`` redoes everything.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softprop_data._atomic import atomic_destination
from softprop_data.errors import SoftPropError
from softprop_data.format.info import describe, summary_text
from softprop_data.format.validate import validate
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.simulate.parallel import usable_cpus
from softprop_data.simulate.presets import get_preset

if TYPE_CHECKING:
    from softprop_data.models.train import Progress

__all__ = ["DemoPlan", "DemoResult", "demo_plan", "run_demo"]

Echo = Callable[[str], None]
ProgressFactory = Callable[[str, int], Callable[[int], None]]
DATASETS = {"toy": "toy-v3", "balloon": "balloon-v3"}
BOARD = "interp"
"""The demo's board of each v3 preset: new sessions drawn like training (the paper's question)."""
RECORDED_PRESETS = {"toy": "toy-v1", "balloon": "balloon-v1"}
"""The recordings show the converters at work: the v1 bodies' two-session captures are enough for that."""
RECORDINGS = {"balloon-rosbag2": ("balloon", "rosbag2"), "toy-lcm": ("toy", "lcm"), "balloon-raw": ("balloon", "raw")}
METHODS = ("knn", "rest", "deepsoro")
STAGES_FILE = "stages.json"


def _fractions(leakage: dict[str, Any]) -> str:
    """The leakage report's two near-duplicate fractions, image space and shape space, as one phrase."""
    image = f"image space {float(leakage['near_duplicate_fraction']):.0%}"
    if leakage.get("shape_near_duplicate_fraction") is None:
        return f"{image}, shape space not measured (a v1 preset's split)"
    shape = float(leakage["shape_near_duplicate_fraction"])
    threshold = float(leakage["shape_threshold_mm"])
    return f"{image}, shape space {shape:.0%} ({leakage['shape_distance']} < {threshold:.2f} mm)"


@dataclass(frozen=True)
class DemoPlan:
    """The demo's sizes: small versions of the presets and a fixed number of training steps (reproducible)."""

    frames_per_session: int
    recording_frames: int
    train_steps: int
    image_res: int
    train_points: int
    predict_points: int
    bench_points: tuple[int, ...]

    def signature(self, stage: str) -> str:
        text = json.dumps({"stage": stage, **asdict(self)}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def demo_plan(quick: bool) -> DemoPlan:
    if quick:
        return DemoPlan(8, 12, 12, 32, 512, 4096, (1024, 4096))
    return DemoPlan(60, 60, 400, 32, 1024, 10_000, (2500, 10_000, 40_000))


@dataclass(frozen=True)
class DemoResult:
    folder: Path
    datasets: dict[str, Path]
    results: dict[str, dict[str, dict[str, Any]]]  # dataset -> method -> results.json
    seconds: float


class _Stages:
    """Which stages finished with which settings: ``stages.json`` in the demo folder."""

    def __init__(self, folder: Path, plan: DemoPlan, overwrite: bool, echo: Echo) -> None:
        self.path = folder / STAGES_FILE
        self.plan, self.echo = plan, echo
        self.done: dict[str, str] = {}
        if self.path.exists() and not overwrite:
            try:
                self.done = dict(json.loads(self.path.read_text()))
            except (OSError, ValueError):
                self.done = {}

    def finished(self, stage: str, outputs: list[Path]) -> bool:
        if self.done.get(stage) == self.plan.signature(stage) and all(path.exists() for path in outputs):
            self.echo(f"    already done (rerun with --overwrite to redo): {', '.join(path.name for path in outputs)}")
            return True
        return False

    def mark(self, stage: str) -> None:
        self.done[stage] = self.plan.signature(stage)
        with atomic_destination(self.path) as temporary:
            temporary.write_text(json.dumps(self.done, indent=2))


@dataclass
class _Demo:
    folder: Path
    plan: DemoPlan
    stages: _Stages
    echo: Echo
    progress: ProgressFactory

    def path(self, *parts: str) -> Path:
        return self.folder.joinpath(*parts)

    def config(self, preset_name: str) -> SimulationConfig:
        preset = get_preset(preset_name)
        return preset.config(min(1.0, self.plan.frames_per_session / preset.frames_per_session))

    # -- 1 and 2: data ----------------------------------------------------------------------

    def simulate_datasets(self) -> dict[str, Path]:
        self.echo("[1] simulate small versions of the toy-v3 and balloon-v3 presets, and record v1 captures")
        datasets = {name: self.path(f"{name}.h5") for name in DATASETS}
        recordings = [self.path(name) for name in RECORDINGS]
        if not self.stages.finished("simulate", [*datasets.values(), *recordings]):
            for name, path in datasets.items():
                config = self.config(DATASETS[name])
                progress = self.progress(f"simulate {name}", config.frames)
                simulate(config, path, "hdf5", overwrite=True, progress=progress, workers=usable_cpus())
                self.echo(f"    {path}: {config.frames} {name} frames, {config.sessions} sessions ({DATASETS[name]})")
            for recording, (name, fmt) in RECORDINGS.items():
                config = replace(self.config(RECORDED_PRESETS[name]), frames=self.plan.recording_frames, sessions=2)
                simulate(config, self.path(recording), fmt, overwrite=True)  # type: ignore[arg-type]
                self.echo(f"    {self.path(recording)}/: {config.frames} {name} frames recorded as {fmt}")
            self.stages.mark("simulate")
        return datasets

    def convert_recordings(self) -> dict[str, Path]:
        from softprop_data.converters import convert

        self.echo("[2] convert the recordings back, then validate and summarise every dataset")
        converted = {recording: self.path(f"{recording}.h5") for recording in RECORDINGS}
        if not self.stages.finished("convert", list(converted.values())):
            for recording, output in converted.items():
                self.echo(f"    convert {recording}/:")
                result = convert(
                    [self.path(recording)],
                    output,
                    overwrite=True,
                    progress=self.progress(f"convert {recording}", self.plan.recording_frames),
                    echo=lambda line: self.echo("      " + line),
                )
                self.echo(f"      {output}: {result.frames} frames, fingerprint {result.fingerprint[:16]}...")
            self.stages.mark("convert")
        return converted

    def check(self, paths: dict[str, Path]) -> None:
        for path in paths.values():
            problems = validate(path)
            if problems:
                raise SoftPropError(f"{path}: the demo wrote an invalid dataset: {problems[0]}; please report this")
            first, *rest = summary_text(describe(path)).splitlines()
            self.echo(f"    valid: {first}" + (f" | {rest[0].strip()}" if rest else ""))

    # -- 3: splits --------------------------------------------------------------------------

    def split(self, datasets: dict[str, Path]) -> dict[str, Path]:
        from softprop_data.splits import make_split, official_split, write_manifest

        self.echo(f"[3] split by session (the presets' {BOARD} boards); the toy also at random")
        splits = {name: self.path(f"{name}-split-session.json") for name in datasets}
        splits["toy-random"] = self.path("toy-split-random.json")
        if not self.stages.finished("split", list(splits.values())):
            for name, dataset in datasets.items():
                official_split(dataset, DATASETS[name], splits[name], board=BOARD, overwrite=True)
            write_manifest(make_split(datasets["toy"], "random"), splits["toy-random"])
            self.stages.mark("split")
        for path in splits.values():
            manifest = json.loads(path.read_text())
            counts = ", ".join(f"{part} {len(body['frame_uids'])}" for part, body in manifest["parts"].items())
            leakage = manifest.get("leakage") or {}
            verdict = leakage.get("verdict", "")
            self.echo(f"    {path.name}: {counts}" + (f"; {verdict}" if verdict else ""))
            if leakage:
                self.echo(f"      near-duplicates: {_fractions(leakage)}")
        return splits

    # -- 4 and 5: methods and scores -----------------------------------------------------------

    def predict(self, datasets: dict[str, Path], splits: dict[str, Path]) -> dict[str, dict[str, Path]]:
        from softprop_data.baselines import run_baseline
        from softprop_data.models import TrainConfig, predict, train

        self.echo(f"[4] knn and rest baselines; deepsoro trained for {self.plan.train_steps} steps on the CPU")
        submissions = {name: {method: self.path(f"{name}-{method}.h5") for method in METHODS} for name in datasets}
        submissions["toy-random"] = {"knn": self.path("toy-random-knn.h5")}
        if self.stages.finished("predict", [path for group in submissions.values() for path in group.values()]):
            return submissions
        for name, dataset in datasets.items():
            for baseline in ("knn", "rest"):
                summary = run_baseline(baseline, dataset, splits[name], submissions[name][baseline], overwrite=True)
                self.echo(f"    {name} {baseline}: {summary.frames} frames, {summary.stored_floats:,} stored floats")
            run_dir = self.path(f"{name}-deepsoro-run")
            shutil.rmtree(run_dir, ignore_errors=True)
            config = TrainConfig(
                steps=self.plan.train_steps,
                eval_every=max(1, self.plan.train_steps // 4),
                image_size=(self.plan.image_res, self.plan.image_res),
                points=self.plan.train_points,
            )
            run = train(dataset, splits[name], run_dir, config, progress=self._loss_progress(name))
            best = run["best"]
            where = "" if best is None else f", best val loss {best['val_loss']:.4f}"
            steps = run.get("step", self.plan.train_steps)
            self.echo(f"    {name} deepsoro: {steps} steps{where}, {run['parameters']['total']:,} weights")
            predict(
                run_dir,
                dataset,
                splits[name],
                submissions[name]["deepsoro"],
                points=self.plan.predict_points,
                overwrite=True,
            )
        run_baseline("knn", datasets["toy"], splits["toy-random"], submissions["toy-random"]["knn"], overwrite=True)
        self.stages.mark("predict")
        return submissions

    def _loss_progress(self, name: str) -> Callable[[Progress], None]:
        advance = self.progress(f"train deepsoro on {name}", 0)

        def update(state: Progress) -> None:
            advance(1)

        return update

    def score(
        self, datasets: dict[str, Path], splits: dict[str, Path], submissions: dict[str, dict[str, Path]]
    ) -> dict[str, dict[str, dict[str, Any]]]:
        from softprop_data.scoring.score import score_submission

        self.echo("[5] score every submission: plain and occlusion-aware (visible_*)")
        results: dict[str, dict[str, dict[str, Any]]] = {}
        for name, group in submissions.items():
            dataset = datasets[name.split("-")[0]]
            for method, submission in group.items():
                folder = self.path("scores", f"{name}-{method}")
                if not (self.stages.done.get("score") == self.plan.signature("score") and folder.exists()):
                    shutil.rmtree(folder, ignore_errors=True)
                    score_submission(dataset, splits[name], submission, folder)
                results.setdefault(name, {})[method] = json.loads((folder / "results.json").read_text())
        self.stages.mark("score")
        toy_random, toy_session = results["toy-random"]["knn"], results["toy"]["knn"]
        self.echo(
            f"    knn on the toy: {toy_random['hausdorff_mm']['mean']:.2f} mm on the random split against "
            f"{toy_session['hausdorff_mm']['mean']:.2f} mm by session: neighbouring frames flatter it"
        )
        return results

    # -- 6 and 7: leaderboard and figures ----------------------------------------------------

    def leaderboard(
        self, datasets: dict[str, Path], splits: dict[str, Path], submissions: dict[str, dict[str, Path]]
    ) -> None:
        from softprop_data.leaderboard import LeaderboardStore, submit, write_board

        self.echo("[6] submit each method to a leaderboard store in the folder and render its pages")
        store = self.path("leaderboard", "leaderboard.sqlite")
        pages = [self.path("leaderboard", "index.html"), self.path("leaderboard", "README.md")]
        if self.stages.finished("leaderboard", [store, *pages]):
            return
        for path in store.parent.glob("leaderboard.sqlite*"):
            path.unlink()
        for name in datasets:
            for method in METHODS:
                submit(
                    datasets[name],
                    splits[name],
                    submissions[name][method],
                    method=method,
                    store=store,
                    authors="softprop-data demo",
                    description=f"demo reference {method}",
                )
        with LeaderboardStore(store) as opened:
            written = write_board([entry for _, entry in opened.entries()], store.parent)
        self.echo(f"    {store.parent}/: README.md, index.html and {len(written) - 2} entries/*.json")
        self.stages.mark("leaderboard")

    def figures(
        self, datasets: dict[str, Path], splits: dict[str, Path], submissions: dict[str, dict[str, Path]]
    ) -> None:
        import torch

        from softprop_data.figures import plot_bench, show_frame
        from softprop_data.models.bench import bench_network
        from softprop_data.models.checkpoint import load_network

        self.echo("[7] figures: a test frame of each body with deepsoro's errors, and inference speed")
        outputs = [self.path("figures", f"{name}-frame.png") for name in datasets] + [self.path("figures", "bench.png")]
        if self.stages.finished("figures", outputs):
            return
        for name in datasets:
            uid = json.loads(splits[name].read_text())["parts"]["test"]["frame_uids"][0]
            drawn = show_frame(
                datasets[name],
                uid,
                self.path("figures", f"{name}-frame.png"),
                submission=submissions[name]["deepsoro"],
                overwrite=True,
            )
            self.echo(f"    {drawn.path}: frame {uid}, view {drawn.view}")
        network, _, body = load_network(self.path("toy-deepsoro-run"))
        rows = bench_network(
            network, self.plan.bench_points, torch.device("cpu"), body=body, min_seconds=0.5, plain=False
        )
        table = [{"points": row.points, "hz": row.hz, "device": "CPU (this machine)"} for row in rows]
        plot_bench(table, self.path("figures", "bench.png"), overwrite=True)
        rates = ", ".join(f"{row['hz']:.1f} Hz at {row['points']:,}" for row in table)
        self.echo(f"    {self.path('figures', 'bench.png')}: toy network, batch 1: {rates}")
        self.stages.mark("figures")


_PAPER_REDUCTION = {"toy": ("free", 77), "balloon": ("compliant", 51)}


def final_table(results: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """The demo's closing table and the reduction against KNN, as the paper states it."""
    lines = [
        f"  {'dataset':<9}{'method':<10}{'Hausdorff mm: mean':>19}{'median':>8}{'max':>8}{'rel. err':>10}"
        f"{'Chamfer':>9}{'F@5mm':>7}{'visible H.':>11}{'ms/frame':>10}"
    ]
    for name in DATASETS:
        for method in METHODS:
            result = results[name][method]
            hausdorff = result["hausdorff_mm"]
            runtime = result.get("runtime_ms_per_frame")
            lines.append(
                f"  {name:<9}{method:<10}{hausdorff['mean']:>19.2f}{hausdorff['median']:>8.2f}{hausdorff['max']:>8.2f}"
                f"{result['relative_error']:>10.4f}{result['chamfer_mm']['mean']:>9.2f}"
                f"{result['fscore@5mm']['mean']:>7.3f}{result['visible_hausdorff_mm']['mean']:>11.2f}"
                f"{'' if runtime is None else f'{runtime:.2f}':>10}"
            )
    for name, (kind, paper) in _PAPER_REDUCTION.items():
        model, knn = results[name]["deepsoro"]["hausdorff_mm"]["mean"], results[name]["knn"]["hausdorff_mm"]["mean"]
        change = 100.0 * (1.0 - model / knn)
        wording = f"{change:.0f}% lower" if change >= 0 else f"{-change:.0f}% higher"
        lines.append(
            f"  {name} ({kind} deformation): deepsoro's mean Hausdorff is {wording} than KNN's "
            f"(the paper: {paper}% lower, after 500 epochs on a GPU)"
        )
    return lines


def run_demo(folder: Path, *, quick: bool, overwrite: bool, echo: Echo, progress: ProgressFactory) -> DemoResult:
    started = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    plan = demo_plan(quick)
    demo = _Demo(folder, plan, _Stages(folder, plan, overwrite, echo), echo, progress)
    datasets = demo.simulate_datasets()
    converted = demo.convert_recordings()
    demo.check({**datasets, **converted})
    splits = demo.split(datasets)
    submissions = demo.predict(datasets, splits)
    results = demo.score(datasets, splits, submissions)
    demo.leaderboard(datasets, splits, submissions)
    demo.figures(datasets, splits, submissions)
    echo("[8] the final table (test parts of the session splits)")
    for line in final_table(results):
        echo(line)
    seconds = time.perf_counter() - started
    echo(f"demo finished in {seconds:.0f} s; everything is under {folder}/")
    return DemoResult(folder, {**datasets, **converted}, results, seconds)
