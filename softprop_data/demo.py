"""``softprop-data demo``: the main job end to end on the simulator, stage by stage.

Stages so far: simulate a balloon capture (one camera, compliant deformation, occluding hands)
and a toy capture (five cameras, free deformation, tags), validate both, and summarise them;
then record the balloon as a ROS2 bag, as a rig would, and convert it back with its sync report;
then split the toy by session and at random, to show what the leakage report sees; then fit the
KNN and rest-shape baselines on each split and score them.
Each stage's output is kept under the demo folder; a rerun resumes from the finished stages.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from softprop_data.baselines import run_baseline
from softprop_data.converters import convert
from softprop_data.errors import SoftPropError
from softprop_data.format.info import describe, summary_text
from softprop_data.format.reader import attribute_text, open_hdf5
from softprop_data.format.validate import validate
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

__all__ = ["DemoResult", "demo_configs", "run_demo"]

Echo = Callable[[str], None]
ProgressFactory = Callable[[str, int], Callable[[int], None]]


@dataclass(frozen=True)
class DemoResult:
    folder: Path
    datasets: dict[str, Path]
    seconds: float


def demo_configs(quick: bool) -> dict[str, SimulationConfig]:
    """The demo's captures: small versions of the balloon and toy benchmark sets."""
    frames = 48 if quick else 400
    return {
        "balloon": SimulationConfig("balloon", frames=frames, sessions=4, seed=1),
        "toy": SimulationConfig("toy", frames=frames, sessions=4, seed=2),
    }


def _already_done(path: Path, config: SimulationConfig) -> bool:
    """A finished stage left a valid dataset made from the same configuration."""
    if not path.exists():
        return False
    try:
        with open_hdf5(path) as file:
            same = attribute_text(file.attrs.get("source_sha256", "")) == config.sha256()
    except SoftPropError:
        return False
    return same and not validate(path)


def _recorded_from(export: Path, config: SimulationConfig) -> bool:
    """The export folder was recorded from this configuration (its mapping cites the config's sha256)."""
    from softprop_data.capture.mapping import read_mapping

    try:
        return read_mapping(export / "mapping.toml").source.sha256 == config.sha256()
    except SoftPropError:
        return False


def _convert_stage(
    folder: Path, config: SimulationConfig, echo: Echo, progress: ProgressFactory, overwrite: bool
) -> Path:
    """Record the balloon as a rosbag2 export, as a rig would, and convert it back."""
    recording = replace(config, frames=min(config.frames, 120), sessions=2)
    export = folder / "balloon-rosbag2"
    output = folder / "balloon-from-rosbag2.h5"
    echo(f"[3] record the balloon as ROS2 bags ({recording.frames} frames) and convert them back")
    if output.exists() and not overwrite and _recorded_from(export, recording) and not validate(output):
        echo(f"    {output} is already done (use --overwrite to make it again)")
        return output
    simulate(recording, export, "rosbag2", overwrite=True, progress=progress("record rosbag2", recording.frames))
    result = convert(
        [export], output, progress=progress("convert", recording.frames), echo=lambda line: echo("    " + line)
    )
    echo(f"    wrote {output}: {result.frames} frames, fingerprint {result.fingerprint[:16]}...")
    return output


def _split_stage(folder: Path, dataset: Path, echo: Echo) -> None:
    """Split the toy by whole sessions and at random over frames: the leakage report tells them apart."""
    echo("[4] split the toy by session and at random over frames")
    for method in ("session", "random"):
        manifest = make_split(dataset, method)
        path = folder / f"toy-split-{method}.json"
        sha256 = write_manifest(manifest, path)
        counts = ", ".join(f"{part.name} {len(part.frame_uids)}" for part in manifest.parts)
        echo(f"    {path}: {counts}; sha256 {sha256[:16]}...")
        if manifest.leakage is not None:
            echo(f"      {manifest.leakage.verdict}")


def _baseline_stage(folder: Path, dataset: Path, echo: Echo) -> None:
    """The paper's KNN and the rest shape on both splits: the random split flatters KNN."""
    echo("[5] fit the knn and rest baselines on each split and score them on its test part")
    for method in ("session", "random"):
        split = folder / f"toy-split-{method}.json"
        for name in ("knn", "rest"):
            submission = folder / f"toy-{name}-{method}.h5"
            scores = folder / f"toy-{name}-{method}-scores"
            if scores.exists():
                shutil.rmtree(scores)
            run_baseline(name, dataset, split, submission)
            results = score_submission(dataset, split, submission, scores).results
            hausdorff = results["hausdorff_mm"]
            line = f"    {method:<8} {name:<5} Hausdorff mean {hausdorff['mean']:6.2f} mm, "
            line += f"median {hausdorff['median']:6.2f}, max {hausdorff['max']:6.2f}; "
            line += f"relative error {results['relative_error']:.4f}; Chamfer {results['chamfer_mm']['mean']:.2f} mm; "
            line += f"F@5mm {results['fscore@5mm']['mean']:.3f}"
            echo(line)


def run_demo(folder: Path, *, quick: bool, overwrite: bool, echo: Echo, progress: ProgressFactory) -> DemoResult:
    started = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    datasets = {}
    for number, (name, config) in enumerate(demo_configs(quick).items(), start=1):
        path = folder / f"{name}.h5"
        datasets[name] = path
        echo(f"[{number}] simulate {name}: {config.frames} frames, {config.sessions} sessions, seed {config.seed}")
        if _already_done(path, config) and not overwrite:
            echo(f"    {path} is already done (use --overwrite to make it again)")
        else:
            stage_start = time.perf_counter()
            simulate(config, path, "hdf5", overwrite=True, progress=progress(f"simulate {name}", config.frames))
            echo(f"    wrote {path} in {time.perf_counter() - stage_start:.1f} s")
        problems = validate(path)
        if problems:
            raise SoftPropError(f"{path}: the simulator wrote an invalid dataset: {problems[0]}; please report this")
        echo(f"    validate: {path} is a valid softprop dataset")
        echo("    " + summary_text(describe(path)).replace("\n", "\n    "))
    datasets["balloon-from-rosbag2"] = _convert_stage(folder, demo_configs(quick)["balloon"], echo, progress, overwrite)
    _split_stage(folder, datasets["toy"], echo)
    _baseline_stage(folder, datasets["toy"], echo)
    seconds = time.perf_counter() - started
    echo(f"demo finished in {seconds:.1f} s; everything is under {folder}/")
    return DemoResult(folder, datasets, seconds)
