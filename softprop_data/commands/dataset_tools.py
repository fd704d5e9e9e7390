"""Commands: ``show`` (a frame as the paper draws it) and ``card`` (a Croissant description of a file)."""

from __future__ import annotations

from pathlib import Path

import click

from softprop_data.commands.common import INPUT_FILE, json_option, output_option, overwrite_option, print_json, progress

__all__ = ["COMMANDS"]

_FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


@click.command()
@click.argument("dataset", type=INPUT_FILE)
@click.option("--frame", "frame_uid", required=True, help="The frame's uid, e.g. s04/000120.")
@click.option(
    "--submission", type=INPUT_FILE, help="Also draw this submission's prediction of the frame and its error."
)
@click.option("--view", help="The outside view whose ground truth is drawn (default: the first with a cloud).")
@output_option("The figure to write: .png, .pdf or .svg.")
@overwrite_option()
@json_option("Print what was drawn as JSON.")
def show(
    dataset: Path,
    frame_uid: str,
    submission: Path | None,
    view: str | None,
    output: Path,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Draw one frame: internal images, ground truth and prediction coloured by depth, the error in mm."""
    if output.suffix.lower() not in _FIGURE_SUFFIXES:
        raise click.BadParameter(f"{output} is not a .png, .pdf or .svg file name", param_hint="-o/--output")
    from softprop_data.figures import show_frame

    drawn = show_frame(dataset, frame_uid, output, submission=submission, view=view, overwrite=overwrite)
    if as_json:
        print_json(drawn.to_dict())
        return
    line = f"{drawn.path}: frame {drawn.frame_uid}, ground truth from {drawn.view}"
    if drawn.hausdorff_mm is not None and drawn.mean_error_mm is not None:
        line += f"; Hausdorff {drawn.hausdorff_mm:.1f} mm, mean prediction error {drawn.mean_error_mm:.1f} mm"
        line += " (on the rebuilt colour image)" if drawn.error_panel == "reprojected" else " (in 3D)"
    click.echo(line)


@click.command()
@click.argument("dataset", type=INPUT_FILE)
@output_option("The Croissant JSON-LD file to write, e.g. croissant.json.")
@click.option("--name", help="Dataset name (default: the file's /@name).")
@click.option("--description", help="Dataset description (default: the file's, or a summary of its contents).")
@click.option("--url", help="The dataset's web page.")
@click.option("--content-url", help="Where the HDF5 file is downloaded from (default: its file name).")
@click.option("--license", "license_", help="Licence: an SPDX id or a URL (default: the file's license metadata).")
@click.option("--citation", help="How to cite the dataset, e.g. BibTeX (default: the file's citation metadata).")
@click.option("--version", "version", help="Dataset version, MAJOR.MINOR.PATCH (default: the file's).")
@click.option("--date-published", help="ISO 8601 date (default: the file's creation date).")
@overwrite_option()
@json_option("Print the card's path, sha256 and missing fields as JSON.")
def card(
    dataset: Path,
    output: Path,
    name: str | None,
    description: str | None,
    url: str | None,
    content_url: str | None,
    license_: str | None,
    citation: str | None,
    version: str | None,
    date_published: str | None,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Write an MLCommons Croissant 1.0 JSON-LD card of DATASET: record sets, licence, citation, sha256."""
    from softprop_data.format.croissant import CardInfo, write_card

    info = CardInfo(name, description, url, content_url, license_, citation, version, date_published)
    sha256_progress = progress("sha256", dataset.stat().st_size, "B")
    written = write_card(dataset, output, info, progress=sha256_progress, overwrite=overwrite)
    if as_json:
        print_json(written.to_dict())
        return
    click.echo(f"{written.path}: Croissant 1.0 card of {dataset} (sha256 {written.sha256})")
    if written.missing:
        click.echo(
            f"  left out, as the file does not say: {', '.join(written.missing)}; "
            "pass --license, --citation, --version or --date-published"
        )


COMMANDS: list[click.Command] = [show, card]
