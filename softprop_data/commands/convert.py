"""Commands: ``convert`` (recordings to a dataset, or ``--inspect`` what they hold) and ``register`` (ICP)."""

from __future__ import annotations

from pathlib import Path

import click

from softprop_data.commands.common import (
    OUTPUT_FILE,
    count_option,
    image_encoding_option,
    json_option,
    mapping_option,
    output_option,
    overwrite_option,
    print_json,
    progress,
    workers_option,
)
from softprop_data.commands.scheduling import scheduler_option

__all__ = ["COMMANDS"]


@click.command()
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("-o", "--output", type=OUTPUT_FILE, help="The softprop dataset to write.")
@mapping_option("Mapping file (default: mapping.toml in or beside the source).")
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
    "--body-size-mm",
    type=click.FloatRange(min=0.0, min_open=True, max=1e6),
    help="Body size in mm (at most 1e6), for the relative error.",
)
@click.option(
    "--tolerance-ms",
    type=click.FloatRange(min=0.0, min_open=True, max=600_000.0),
    help="Largest stamp difference paired into a frame (at most 600000, ten minutes).",
)
@image_encoding_option("How internal images are stored.")
@click.option(
    "--normalization",
    type=click.Choice(["data", "mapping"]),
    default="data",
    show_default=True,
    help="data: fit the [-1, 1] cube to every cloud written; mapping: keep the mapping's centre and scale.",
)
@click.option(
    "--raw-pattern",
    type=click.Choice(["rgbd", "rgbd-tiff"]),
    help="Read a raw folder without capture.json by a preset pattern: "
    "rgbd = color/*.jpg, depth/*.png, camera_primesense.json; rgbd-tiff = the same with depth/*.tif.",
)
@click.option(
    "--on-error",
    type=click.Choice(["fail", "skip"]),
    default="fail",
    show_default=True,
    help="skip: leave bad messages out and report them.",
)
@scheduler_option("With Dask, each recording (session) converts in its own task, then the shards merge.")
@workers_option("Worker processes of --scheduler dask.")
@overwrite_option()
@json_option("Print the result (or the inspection) as JSON.")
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
    from softprop_data.converters import ConvertOptions
    from softprop_data.converters.distributed import convert_sources
    from softprop_data.converters.raw import RawPattern

    if inspect:
        if len(sources) != 1:
            raise click.UsageError("--inspect takes exactly one SOURCE")
        _inspect(sources[0], lcm_types, as_json)
        return
    if output is None:
        raise click.UsageError("give -o OUTPUT (or --inspect)")
    options = ConvertOptions(
        on_error=on_error,  # type: ignore[arg-type]
        session_id=session_id,
        operator=operator,
        deformation=deformation,  # type: ignore[arg-type]
        body=body_name,
        body_size_mm=body_size_mm,
        tolerance_ms=tolerance_ms,
        image_encoding=image_encoding,  # type: ignore[arg-type]
        raw_pattern=None if raw_pattern is None else RawPattern.preset(raw_pattern),
        normalization=normalization,  # type: ignore[arg-type]
    )
    result = convert_sources(
        sources,
        output,
        scheduler=scheduler,
        workers=workers,
        mapping_path=mapping_path,
        options=options,
        overwrite=overwrite,
        progress=progress("convert", None),
        echo=None if as_json else click.echo,
    )
    if as_json:
        print_json(result.to_dict())
        return
    for bad in result.bad_messages:
        click.echo(f"skipped: {bad.source}: topic {bad.topic!r} at {bad.time_ns}: {bad.reason}")
    click.echo(
        f"{result.path}: {result.frames} frames in {len(result.reports)} sessions, fingerprint {result.fingerprint}"
    )


def _inspect(source: Path, lcm_types: tuple[Path, ...], as_json: bool) -> None:
    from softprop_data.converters import ExportInspection, inspect_path
    from softprop_data.converters.inspection import starter_mapping_text

    found = inspect_path(source, type_paths=lcm_types)
    if isinstance(found, ExportInspection):
        if as_json:
            print_json(found.to_json())
            return
        for inspection in found.recordings:
            click.echo(f"{inspection.path} ({inspection.kind})")
            click.echo("topic\ttype\tcount\trate\tspan\tfirst_ns")
            for line in inspection.lines():
                click.echo(line)
        click.echo(f"mapping: {found.mapping}")
        return
    if as_json:
        print_json(found.to_dict())
        return
    click.echo("topic\ttype\tcount\trate\tspan\tfirst_ns")
    for line in found.lines():
        click.echo(line)
    click.echo("")
    click.echo(starter_mapping_text(found), nl=False)


@click.command()
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@output_option("The mapping file to write, with the registered extrinsics.", OUTPUT_FILE)
@mapping_option("Mapping with the initial guesses (default: mapping.toml in or beside SOURCE).")
@click.option("--reference", help="The view the others are registered onto (default: the mapping's first).")
@count_option("--frames", default=5, help="Depth frames of the target used per view.", cap="register_frames")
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
@overwrite_option()
@json_option("Print each view's transform, fitness and RMSE as JSON.")
def register(
    source: Path,
    output: Path,
    mapping_path: Path | None,
    reference: str | None,
    frames: int,
    max_distance_mm: float,
    min_fitness: float,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Register every external view by ICP on a recording of a target (a box or corner, not a lone plane)."""
    from softprop_data.converters.register import register_extrinsics, registrations_to_dict

    found = register_extrinsics(
        source,
        output,
        mapping_path=mapping_path,
        reference=reference,
        frames=frames,
        max_distance_mm=max_distance_mm,
        min_fitness=min_fitness,
        overwrite=overwrite,
    )
    if as_json:
        print_json(registrations_to_dict(found))
        return
    for view, result in found.items():
        click.echo(
            f"{view}: fitness {result.fitness:.3f}, inlier RMSE {result.rmse_mm:.2f} mm, converged {result.converged}"
        )
    click.echo(f"{output}: mapping with the registered extrinsics")


COMMANDS: list[click.Command] = [convert, register]
