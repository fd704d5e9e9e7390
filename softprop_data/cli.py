"""The ``softprop-data`` command line: parse arguments, call the library, print.

Bad data (any ``SoftPropError``) prints one line and exits 1; bad usage exits 2 (click).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from softprop_data import commands
from softprop_data.commands.common import print_json as _print_json
from softprop_data.commands.common import progress as _progress
from softprop_data.commands.scheduling import scheduler_option
from softprop_data.errors import OutputExistsError, SoftPropError
from softprop_data.simulate.presets import PRESETS as SIMULATION_PRESETS
from softprop_data.simulate.run import FORMATS as SIMULATION_FORMATS
from softprop_data.simulate.simulator import DEFAULT_IMAGE_SIZE, MIN_DEPTH_SIZE, MIN_IMAGE_SIZE, SimulationConfig

EXIT_BAD_DATA = 1
EXIT_BAD_USAGE = 2


class _Group(click.Group):
    """Turns library errors into one line on stderr and exit status 1, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except OutputExistsError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_USAGE)
        except SoftPropError as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(EXIT_BAD_DATA)
        except KeyboardInterrupt:
            click.echo("interrupted; nothing was written", err=True)
            sys.exit(130)


ExistingFile = click.Path(exists=False, dir_okay=False, path_type=Path)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="softprop-data", prog_name="softprop-data")
def main() -> None:
    """Soft-robot proprioception datasets: simulate, convert, register, validate, inspect."""


@main.command()
@click.argument("file", type=ExistingFile)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON object {valid, problems} instead of text.")
@click.option("--no-fingerprint", is_flag=True, help="Skip re-hashing the content (faster on large files).")
def validate(file: Path, as_json: bool, no_fingerprint: bool) -> None:
    """Check FILE against the softprop format; print every problem, one a line.

    Exits 0 when the file is valid and 1 when it is not.
    """
    from softprop_data.format.validate import validate as validate_file

    problems = validate_file(file, check_fingerprint=not no_fingerprint)
    if as_json:
        _print_json({"file": str(file), "valid": not problems, "problems": [problem.to_dict() for problem in problems]})
    elif problems:
        for problem in problems:
            click.echo(str(problem))
    else:
        click.echo(f"{file}: valid softprop dataset")
    if problems:
        sys.exit(EXIT_BAD_DATA)


@main.command()
@click.argument("file", type=ExistingFile)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as a JSON object.")
def info(file: Path, as_json: bool) -> None:
    """Summarise FILE: schema, body, cameras, views, sessions, totals, fingerprint, sizes."""
    from softprop_data.format.info import describe, summary_text

    summary = describe(file)
    if as_json:
        _print_json(summary.to_dict())
    else:
        click.echo(summary_text(summary))


@main.command()
@click.argument("file", type=ExistingFile)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Where to write the migrated file (a new path).",
)
def migrate(file: Path, output: Path) -> None:
    """Rewrite FILE, made under an older major schema version, in the current version."""
    from softprop_data.format.migrate import migrate as migrate_file

    result = migrate_file(file, output)
    click.echo(
        f"{result.destination}: migrated from {result.from_version} to {result.to_version} ({', '.join(result.steps)})"
    )


class _Size(click.ParamType):  # type: ignore[type-arg]
    """WIDTHxHEIGHT in pixels, each at least ``minimum``."""

    name = "WxH"

    def __init__(self, minimum: int) -> None:
        self.minimum = minimum

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> tuple[int, int]:
        if isinstance(value, tuple):
            return value
        parts = str(value).lower().split("x")
        if len(parts) != 2 or not all(part.isdigit() for part in parts):
            self.fail(f"{value!r} is not WIDTHxHEIGHT, e.g. 320x240", param, ctx)
        width, height = int(parts[0]), int(parts[1])
        if min(width, height) < self.minimum:
            self.fail(f"{value} is too small to render; use at least {self.minimum}x{self.minimum}", param, ctx)
        return width, height


@main.command()
@click.option("--body", type=click.Choice(["balloon", "toy", "finger"]), help="Which soft body to simulate.")
@click.option(
    "--preset",
    type=click.Choice(list(SIMULATION_PRESETS)),
    help="A canonical benchmark set (docs/presets.md): fixes body, frames, sessions and seed; "
    "rendering options given explicitly still override.",
)
@click.option(
    "--scale",
    type=click.FloatRange(0.0, 1.0, min_open=True),
    default=1.0,
    show_default=True,
    help="With --preset: the share of each session's frames, for a small version of the same set.",
)
@click.option("--frames", type=click.IntRange(min=1), default=400, show_default=True, help="Frames over all sessions.")
@click.option(
    "--sessions",
    type=click.IntRange(min=1),
    default=4,
    show_default=True,
    help="Recording sessions, one operator each.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Same seed, same data.")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(list(SIMULATION_FORMATS)),
    default="hdf5",
    show_default=True,
    help="hdf5: a softprop dataset of exactly synchronised frames; the others: the streams a rig records, "
    "with a mapping file.",
)
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), required=True, help="Dataset file (hdf5) or export folder."
)
@click.option(
    "--views",
    type=click.IntRange(1, 2),
    default=1,
    show_default=True,
    help="Outside depth cameras; two alternate frames.",
)
@click.option(
    "--image-size",
    type=click.IntRange(min=MIN_IMAGE_SIZE),
    default=DEFAULT_IMAGE_SIZE,
    show_default=True,
    help="Internal camera images are SIZE x SIZE.",
)
@click.option(
    "--depth-size",
    type=_Size(MIN_DEPTH_SIZE),
    default="320x240",
    show_default=True,
    help="Depth (and registered colour) image size.",
)
@click.option(
    "--fov-deg",
    type=click.FloatRange(30.0, 170.0),
    default=None,
    help="Horizontal field of view of the internal cameras (default: each body's own, 100 to 140).",
)
@click.option(
    "--image-encoding",
    type=click.Choice(["raw", "png", "jpeg"]),
    default="raw",
    show_default=True,
    help="How hdf5 output stores internal images.",
)
@click.option(
    "--truth", is_flag=True, help="hdf5: also write OUTPUT.truth.h5 with full deformed surfaces and occlusion masks."
)
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as a JSON object.")
def simulate(
    body: str | None,
    preset: str | None,
    scale: float,
    frames: int,
    sessions: int,
    seed: int,
    fmt: str,
    output: Path,
    views: int,
    image_size: int,
    depth_size: tuple[int, int],
    fov_deg: float | None,
    image_encoding: str,
    truth: bool,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Simulate a soft body with internal cameras and outside depth cameras (or a canonical --preset)."""
    from softprop_data.simulate import simulate as run_simulation

    if output.exists() and not overwrite:
        raise click.UsageError(f"{output} already exists; pass --overwrite to replace it")
    if fmt == "hdf5" and output.is_dir():
        raise click.UsageError(f"{output} is a folder; give a file name for --format hdf5")
    truth_file = output.with_name(output.name + ".truth.h5")
    if truth and truth_file.exists() and not overwrite:
        raise click.UsageError(f"{truth_file} already exists; pass --overwrite to replace it")
    rendering = {"views": views, "image_size": (image_size, image_size), "depth_size": depth_size, "fov_deg": fov_deg}
    config = _simulation_config(body, preset, scale, frames, sessions, seed, rendering)
    body, frames, sessions, seed = config.body, config.frames, config.sessions, config.seed
    written = run_simulation(
        config,
        output,
        fmt,  # type: ignore[arg-type]
        overwrite=overwrite,
        truth=truth,
        image_encoding=image_encoding,
        progress=_progress(f"simulate {body}", frames)
        if fmt == "hdf5"
        else _progress(f"export {body}", None, "message"),
    )
    if as_json:
        _print_json(
            {
                "output": str(written),
                "format": fmt,
                "body": body,
                "frames": frames,
                "sessions": sessions,
                "seed": seed,
                "preset": preset,
                "scale": scale if preset else None,
                "config_sha256": config.sha256(),
            }
        )
    else:
        named = f" (preset {preset}, scale {scale:g})" if preset else ""
        click.echo(f"{written}: {frames} simulated {body} frames in {sessions} sessions{named} ({fmt})")


_PRESET_FIXES = ("body", "frames", "sessions", "seed")


def _given(name: str) -> bool:
    """The user typed option ``name`` (it does not hold its default)."""
    source = click.get_current_context().get_parameter_source(name)
    return source not in (None, ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP)


def _simulation_config(
    body: str | None,
    preset: str | None,
    scale: float,
    frames: int,
    sessions: int,
    seed: int,
    rendering: dict[str, Any],
) -> SimulationConfig:
    """A preset fixes what the data is (body, frames, sessions, seed); rendering options typed out override it."""
    from softprop_data.simulate.presets import get_preset

    if preset is None:
        if body is None:
            raise click.UsageError("give --body balloon|toy|finger, or --preset NAME")
        if _given("scale"):
            raise click.UsageError("--scale needs --preset; without one, give --frames")
        if frames < sessions:
            raise click.UsageError(
                f"--frames {frames} cannot fill --sessions {sessions}; give at least one frame per session"
            )
        return SimulationConfig(body, frames=frames, sessions=sessions, seed=seed, **rendering)  # type: ignore[arg-type]
    fixed = [f"--{name}" for name in _PRESET_FIXES if _given(name)]
    if fixed:
        pronoun = "it" if len(fixed) == 1 else "them"
        raise click.UsageError(
            f"--preset {preset} fixes {', '.join(fixed)}; leave {pronoun} out (--scale makes a smaller version)"
        )
    return get_preset(preset).config(scale, **{key: value for key, value in rendering.items() if _given(key)})


@main.command()
@click.option(
    "-o",
    "--output",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("demo"),
    show_default=True,
    help="Folder for everything the demo writes.",
)
@click.option("--quick", is_flag=True, help="Small captures: finishes in well under 3 minutes.")
@click.option("--overwrite", is_flag=True, help="Redo every stage instead of resuming finished ones.")
def demo(output: Path, quick: bool, overwrite: bool) -> None:
    """Run the main job end to end on the simulator, printing a summary per stage."""
    from softprop_data.demo import run_demo

    run_demo(output, quick=quick, overwrite=overwrite, echo=click.echo, progress=_progress)


@main.command()
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), help="The softprop dataset to write.")
@click.option(
    "--mapping",
    "mapping_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Mapping file (default: mapping.toml in or beside the source).",
)
@click.option(
    "--inspect",
    is_flag=True,
    help="List every topic or channel of SOURCE (type, count, rate, span) and print a starter mapping.",
)
@click.option(
    "--lcm-types",
    "lcm_types",
    multiple=True,
    type=click.Path(exists=True, path_type=Path),
    help="With --inspect: .lcm type files (or folders) to decode an LCM log's channels.",
)
@click.option("--session-id", help="Session id of the one recording converted.")
@click.option("--operator", help="Operator recorded for every session.")
@click.option("--deformation", type=click.Choice(["free", "compliant"]), help="Deformation kind of every session.")
@click.option("--body", "body_name", help="Body name (default: the mapping's).")
@click.option(
    "--body-size-mm", type=click.FloatRange(min=0.0, min_open=True), help="Body size in mm, for the relative error."
)
@click.option(
    "--tolerance-ms",
    type=click.FloatRange(min=0.0, min_open=True),
    help="Largest stamp difference paired into a frame.",
)
@click.option(
    "--image-encoding",
    type=click.Choice(["raw", "png", "jpeg"]),
    default="raw",
    show_default=True,
    help="How internal images are stored.",
)
@click.option(
    "--normalization",
    type=click.Choice(["data", "mapping"]),
    default="data",
    show_default=True,
    help="data: fit the [-1, 1] cube to every cloud written; mapping: keep the mapping's centre and scale.",
)
@click.option(
    "--raw-pattern",
    type=click.Choice(["rgbd"]),
    help="Read a raw folder without capture.json by a preset pattern: "
    "rgbd = color/*.jpg, depth/*.png, camera_primesense.json.",
)
@click.option(
    "--on-error",
    type=click.Choice(["fail", "skip"]),
    default="fail",
    show_default=True,
    help="skip: leave bad messages out and report them.",
)
@scheduler_option("With Dask, each recording (session) converts in its own task, then the shards merge.")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Worker processes of --scheduler dask.",
)
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the result (or the inspection) as JSON.")
def convert(
    sources: tuple[Path, ...],
    output: Path | None,
    mapping_path: Path | None,
    inspect: bool,
    lcm_types: tuple[Path, ...],
    session_id: str | None,
    operator: str | None,
    deformation: str | None,
    body_name: str | None,
    body_size_mm: float | None,
    tolerance_ms: float | None,
    image_encoding: str,
    normalization: str,
    raw_pattern: str | None,
    on_error: str,
    scheduler: str,
    workers: int,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Convert recordings (ROS bags, LCM logs, raw or legacy DeepSoRo folders, or an export folder) to a dataset."""
    from softprop_data.converters import ConvertOptions, inspect_source
    from softprop_data.converters.distributed import convert_sources
    from softprop_data.converters.inspection import inspect_export, starter_mapping_text
    from softprop_data.converters.raw import RawPattern

    if inspect:
        if len(sources) != 1:
            raise click.UsageError("--inspect takes exactly one SOURCE")
        if (sources[0] / "mapping.toml").is_file():
            inspections = inspect_export(sources[0])
            if as_json:
                _print_json([inspection.to_dict() for inspection in inspections])
                return
            for inspection in inspections:
                click.echo(f"{inspection.path} ({inspection.kind})")
                click.echo("topic\ttype\tcount\trate\tspan\tfirst_ns")
                for line in inspection.lines():
                    click.echo(line)
            click.echo(f"mapping: {sources[0] / 'mapping.toml'}")
            return
        inspection = inspect_source(sources[0], type_paths=lcm_types)
        if as_json:
            _print_json(inspection.to_dict())
            return
        click.echo("topic\ttype\tcount\trate\tspan\tfirst_ns")
        for line in inspection.lines():
            click.echo(line)
        click.echo("")
        click.echo(starter_mapping_text(inspection), nl=False)
        return
    if output is None:
        raise click.UsageError("give -o OUTPUT (or --inspect)")
    if output.exists() and not overwrite:
        raise click.UsageError(f"{output} already exists; pass --overwrite to replace it")
    options = ConvertOptions(
        on_error=on_error,  # type: ignore[arg-type]
        session_id=session_id,
        operator=operator,
        deformation=deformation,  # type: ignore[arg-type]
        body=body_name,
        body_size_mm=body_size_mm,
        tolerance_ms=tolerance_ms,
        image_encoding=image_encoding,  # type: ignore[arg-type]
        raw_pattern=RawPattern.rgbd() if raw_pattern == "rgbd" else None,
        normalization=normalization,  # type: ignore[arg-type]
    )
    echo = None if as_json else click.echo
    result = convert_sources(
        sources,
        output,
        scheduler=scheduler,
        workers=workers,
        mapping_path=mapping_path,
        options=options,
        progress=_progress("convert", None),
        echo=echo,
    )
    if as_json:
        _print_json(
            {
                "output": str(result.path),
                "frames": result.frames,
                "fingerprint": result.fingerprint,
                "sessions": {name: report.to_dict() for name, report in result.reports.items()},
                "bad_messages": [vars(bad) for bad in result.bad_messages],
            }
        )
        return
    for bad in result.bad_messages:
        click.echo(f"skipped: {bad.source}: topic {bad.topic!r} at {bad.time_ns}: {bad.reason}")
    click.echo(
        f"{result.path}: {result.frames} frames in {len(result.reports)} sessions, fingerprint {result.fingerprint}"
    )


@main.command()
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The mapping file to write, with the registered extrinsics.",
)
@click.option(
    "--mapping",
    "mapping_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Mapping with the initial guesses (default: mapping.toml in or beside SOURCE).",
)
@click.option("--reference", help="The view the others are registered onto (default: the mapping's first).")
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=5,
    show_default=True,
    help="Depth frames of the target used per view.",
)
@click.option(
    "--max-distance-mm",
    type=click.FloatRange(min=0.0, min_open=True),
    default=20.0,
    show_default=True,
    help="Largest ICP correspondence distance.",
)
@click.option(
    "--min-fitness",
    type=click.FloatRange(0.0, 1.0),
    default=0.5,
    show_default=True,
    help="Refuse a registration whose inlier fraction is lower.",
)
@click.option("--json", "as_json", is_flag=True, help="Print each view's transform, fitness and RMSE as JSON.")
def register(
    source: Path,
    output: Path,
    mapping_path: Path | None,
    reference: str | None,
    frames: int,
    max_distance_mm: float,
    min_fitness: float,
    as_json: bool,
) -> None:
    """Register every external view by ICP on a recording of a target (a box or corner, not a lone plane)."""
    from softprop_data.converters.register import register_extrinsics

    found = register_extrinsics(
        source,
        output,
        mapping_path=mapping_path,
        reference=reference,
        frames=frames,
        max_distance_mm=max_distance_mm,
        min_fitness=min_fitness,
    )
    if as_json:
        _print_json(
            {
                view: {
                    "T_world_view": result.T_world_view.tolist(),
                    "fitness": result.fitness,
                    "rmse_mm": result.rmse_mm,
                    "converged": result.converged,
                }
                for view, result in found.items()
            }
        )
        return
    for view, result in found.items():
        click.echo(
            f"{view}: fitness {result.fitness:.3f}, inlier RMSE {result.rmse_mm:.2f} mm, converged {result.converged}"
        )
    click.echo(f"{output}: mapping with the registered extrinsics")


@main.command()
@click.argument("target", metavar="DATASET|show")
@click.argument("manifest", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--method",
    type=click.Choice(["random", "session", "stratified", "temporal", "kfold"]),
    default="session",
    show_default=True,
    help="How frames are assigned to parts.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Salt of the stable assignment.")
@click.option("--ratio", default="5:1", show_default=True, help="train:test, e.g. 5:1.")
@click.option(
    "--val-ratio", type=float, default=0.0, show_default=True, help="Share of all frames for a validation part."
)
@click.option("--test-sessions", multiple=True, help="session: these sessions are the test part (repeatable).")
@click.option(
    "--fold",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="session/kfold: which fold is the test part.",
)
@click.option("--folds", type=click.IntRange(min=2), default=5, show_default=True, help="kfold: how many folds.")
@click.option(
    "--by", "by", default="deformation", show_default=True, help="stratified: the session attribute to stratify by."
)
@click.option(
    "--block-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=5.0,
    show_default=True,
    help="temporal/kfold: block length in seconds.",
)
@click.option(
    "--gap-ms",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="temporal/kfold: drop frames this close to another part.",
)
@click.option("--name", help="The split's name (default: dataset-method-seed).")
@click.option(
    "--preset",
    type=click.Choice(list(SIMULATION_PRESETS)),
    help="Write the official split of a dataset simulated with this --preset (any --scale); fixes every other option.",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), help="The manifest to write.")
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest summary as JSON.")
def split(
    target: str,
    manifest: Path | None,
    method: str,
    seed: int,
    ratio: str,
    val_ratio: float,
    test_sessions: tuple[str, ...],
    fold: int,
    folds: int,
    by: str,
    block_s: float,
    gap_ms: float,
    name: str | None,
    preset: str | None,
    output: Path | None,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Split DATASET into train/test (and val) parts with a leakage report; `split show FILE` prints a manifest."""
    from softprop_data.splits import make_split, manifest_sha256, read_manifest, write_manifest

    if target == "show":
        if manifest is None:
            raise click.UsageError("split show needs the manifest file")
        shown = read_manifest(manifest)
        _echo_split(shown, manifest_sha256(manifest), as_json)
        return
    if output is None:
        raise click.UsageError("give -o split.json")
    if output.exists() and not overwrite:
        raise click.UsageError(f"{output} already exists; pass --overwrite to replace it")
    if preset is not None:
        _official_split(Path(target), preset, output, as_json)
        return
    try:
        train_share, test_share = (float(part) for part in ratio.split(":"))
    except ValueError:
        raise click.BadParameter(f"{ratio!r} is not TRAIN:TEST, e.g. 5:1", param_hint="--ratio") from None
    made = make_split(
        Path(target),
        method,  # type: ignore[arg-type]
        seed=seed,
        ratio=(train_share, test_share),
        val_ratio=val_ratio,
        test_sessions=test_sessions,
        fold=fold,
        folds=folds,
        by=by,
        block_s=block_s,
        gap_ms=gap_ms,
        name=name,
        progress=_progress("leakage", None),
    )
    _echo_split(made, write_manifest(made, output), as_json, output)


_SPLIT_OPTIONS = ("method", "seed", "ratio", "val_ratio", "test_sessions", "fold", "folds", "by", "block_s", "gap_ms")


def _official_split(dataset: Path, preset: str, output: Path, as_json: bool) -> None:
    from softprop_data.simulate.presets import official_split

    mixed = [f"--{name.replace('_', '-')}" for name in (*_SPLIT_OPTIONS, "name") if _given(name)]
    if mixed:
        raise click.UsageError(f"--preset {preset} fixes the split; leave out {', '.join(mixed)}")
    written = official_split(dataset, preset, output, progress=_progress("leakage", None))
    _echo_split(written.manifest, written.sha256, as_json, output)
    if not as_json and not written.full_size:
        click.echo(f"  not the full-size {preset} (a --scale version or other options): not the published fingerprint")


def _echo_split(manifest: Any, sha256: str, as_json: bool, path: Path | None = None) -> None:
    if as_json:
        _print_json({"sha256": sha256, **{k: v for k, v in manifest.to_dict().items() if k != "parts"}})
        return
    if path is not None:
        click.echo(f"{path}: split {manifest.name} ({manifest.method}), sha256 {sha256}")
    else:
        click.echo(f"split {manifest.name} ({manifest.method}), sha256 {sha256}")
    click.echo(f"  dataset {manifest.dataset_name}, fingerprint {manifest.dataset_fingerprint}")
    for part in manifest.parts:
        click.echo(f"  {part.name:<8}{len(part.frame_uids)} frames from sessions {', '.join(part.sessions)}")
    if manifest.leakage is not None:
        click.echo(f"  {manifest.leakage.verdict}")


@main.command()
@click.argument("dataset", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--split",
    "split_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="The split manifest the submission was made for.",
)
@click.option(
    "--submission",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The predictions (softprop-submission HDF5).",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for results.json, per_frame.csv and plots (new or empty).",
)
@click.option("--part", default="test", show_default=True, help="The split part to score.")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Threads (local) or worker processes (--scheduler dask) scoring whole frames.",
)
@scheduler_option("With Dask, chunks of frames are scored in tasks; the results equal a local run's.")
@click.option(
    "--labels",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The labels.h5 of a public DATASET (from export-public): the hidden clouds to score against.",
)
@click.option("--json", "as_json", is_flag=True, help="Print results.json instead of a table.")
def score(
    dataset: Path,
    split_path: Path,
    submission: Path,
    output: Path,
    part: str,
    workers: int,
    as_json: bool,
    labels: Path | None = None,
    scheduler: str = "local",
) -> None:
    """Score SUBMISSION on a part of DATASET's split: Hausdorff, Chamfer, F-score, plain and occlusion-aware."""
    # each worker thread scores whole frames; OpenMP inside pykdtree would only oversubscribe the cores
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from softprop_data.scoring.score import score_submission

    result = score_submission(
        dataset,
        split_path,
        submission,
        output,
        part=part,
        workers=workers,
        progress=_progress("score", None),
        labels=labels,
        scheduler=scheduler,
    )
    if as_json:
        _print_json(result.results)
        return
    rows = ["hausdorff_mm", "chamfer_mm", "fscore@5mm", "fscore@10mm", "visible_hausdorff_mm", "legacy_deepsoro"]
    click.echo(
        f"{result.results['method']}: {result.results['frames']} frames of part {part}, "
        f"{result.results['metric_version']}"
    )
    click.echo(f"  {'metric':<24}{'mean':>10}{'median':>10}{'max':>10}{'p95':>10}")
    for name in rows:
        stats = result.results.get(name)
        if isinstance(stats, dict) and "mean" in stats:
            label = name + (" (legacy)" if name == "legacy_deepsoro" else "")
            click.echo(
                f"  {label:<24}{stats['mean']:>10.3f}{stats['median']:>10.3f}{stats['max']:>10.3f}{stats['p95']:>10.3f}"
            )
    click.echo(f"  relative error {result.results['relative_error']:.4f} (mean Hausdorff / body size)")
    click.echo(f"{result.output}: results.json, per_frame.csv, plots")


@main.command()
@click.argument("name", type=click.Choice(["knn", "rest"]))
@click.argument("dataset", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--split",
    "split_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="The split: the baseline fits on its train part.",
)
@click.option(
    "-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True, help="The submission to write."
)
@click.option("--part", default="test", show_default=True, help="The split part to predict.")
@click.option(
    "--dims",
    type=click.IntRange(min=1),
    default=512,
    show_default=True,
    help="knn: PCA components (capped by the training size).",
)
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def baseline(
    name: str, dataset: Path, split_path: Path, output: Path, part: str, dims: int, overwrite: bool, as_json: bool
) -> None:
    """Fit a reference baseline (the paper's knn, or the rest shape) and write its submission."""
    from softprop_data.baselines import run_baseline

    if output.exists() and not overwrite:
        raise click.UsageError(f"{output} already exists; pass --overwrite to replace it")
    summary = run_baseline(name, dataset, split_path, output, part=part, dims=dims, progress=_progress(name, None))
    if as_json:
        _print_json(summary)
        return
    click.echo(
        f"{output}: {name} predictions for {summary['frames']} frames, {summary['runtime_ms_per_frame']:.2f} ms/frame, "
        f"{summary['stored_floats']:,} stored floats"
    )


def _add_command_modules() -> None:
    """Commands that live in their own modules under ``softprop_data.commands``."""
    for command in commands.COMMANDS:
        main.add_command(command)


_add_command_modules()

if __name__ == "__main__":
    main()
