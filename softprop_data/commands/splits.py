"""Command: ``split`` (a dataset into parts, with the leakage report) and ``split show`` (a manifest)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import click

from softprop_data.commands.common import (
    NEW_FILE,
    OUTPUT_FILE,
    capped,
    finite_float,
    given_options,
    json_option,
    overwrite_option,
    print_json,
    progress,
    seed_option,
)
from softprop_data.simulate.presets import BOARDS, PRESETS
from softprop_data.splits.methods import METHODS

if TYPE_CHECKING:
    from softprop_data.splits import SplitManifest

__all__ = ["COMMANDS"]

_SPLIT_OPTIONS = (
    "method",
    "seed",
    "ratio",
    "val_ratio",
    "test_sessions",
    "val_sessions",
    "fold",
    "folds",
    "by",
    "block_s",
    "gap_ms",
)


def _ratio(ctx: click.Context, param: click.Parameter, value: str) -> tuple[float, float]:
    """TRAIN:TEST as two finite positive numbers (``nan:1`` and ``0:1`` are bad usage)."""
    try:
        shares = tuple(float(part) for part in value.split(":"))
    except ValueError:
        shares = ()
    if len(shares) != 2 or not all(math.isfinite(share) and share > 0 for share in shares):
        raise click.BadParameter(f"{value!r} is not TRAIN:TEST with two positive numbers, e.g. 5:1", ctx, param)
    return shares[0], shares[1]


@click.command("split")
@click.argument("target", metavar="DATASET|show")
@click.argument("manifest", required=False, type=NEW_FILE)
@click.option(
    "--method",
    type=click.Choice(list(METHODS)),
    default="session",
    show_default=True,
    help="How frames are assigned to parts.",
)
@seed_option("Salt of the stable assignment.")
@click.option("--ratio", default="5:1", show_default=True, callback=_ratio, help="train:test, e.g. 5:1.")
@click.option(
    "--val-ratio",
    type=float,
    default=0.0,
    show_default=True,
    callback=finite_float(0.0, 1.0),
    help="Share of all frames for a validation part, in [0, 1).",
)
@click.option("--test-sessions", multiple=True, help="session: these sessions are the test part (repeatable).")
@click.option("--val-sessions", multiple=True, help="session: these sessions are the val part (repeatable).")
@click.option(
    "--fold",
    type=capped("fold"),
    default=0,
    show_default=True,
    help="session/kfold: which fold is the test part.",
)
@click.option("--folds", type=capped("folds"), default=5, show_default=True, help="kfold: how many folds.")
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
    type=click.Choice(list(PRESETS)),
    help="Write the official split of a dataset simulated with this --preset (any --scale); fixes every other option.",
)
@click.option(
    "--board",
    type=click.Choice(list(BOARDS)),
    help="With a v3 --preset: which of its two boards' manifests to write (both share the train and val parts).",
)
@click.option("-o", "--output", type=OUTPUT_FILE, help="The manifest to write.")
@overwrite_option()
@json_option("Print the manifest summary as JSON.")
def split(
    target: str,
    manifest: Path | None,
    method: str,
    seed: int,
    ratio: tuple[float, float],
    val_ratio: float,
    test_sessions: tuple[str, ...],
    val_sessions: tuple[str, ...],
    fold: int,
    folds: int,
    by: str,
    block_s: float,
    gap_ms: float,
    name: str | None,
    preset: str | None,
    board: str | None,
    output: Path | None,
    overwrite: bool,
    as_json: bool,
) -> None:
    """Split DATASET into train/test (and val) parts with a leakage report; `split show FILE` prints a manifest."""
    from softprop_data.splits import SplitOptions, manifest_sha256, read_manifest, write_split

    if target == "show":
        if manifest is None:
            raise click.UsageError("split show needs the manifest file")
        _echo_split(read_manifest(manifest), manifest_sha256(manifest), as_json)
        return
    if output is None:
        raise click.UsageError("give -o split.json")
    if board is not None and preset is None:
        raise click.UsageError(f"--board {board} needs a v3 --preset; without one, leave out --board")
    if preset is not None:
        _official_split(Path(target), preset, board, output, overwrite, as_json)
        return
    options = SplitOptions(ratio, val_ratio, test_sessions, fold, folds, by, block_s, gap_ms, val_sessions)
    written = write_split(
        Path(target),
        method,  # type: ignore[arg-type]
        output,
        options,
        seed=seed,
        name=name,
        overwrite=overwrite,
        progress=progress("leakage", None),
    )
    _echo_split(written.manifest, written.sha256, as_json, output)


def _official_split(
    dataset: Path, preset: str, board: str | None, output: Path, overwrite: bool, as_json: bool
) -> None:
    from softprop_data.splits import official_split

    given = given_options(*_SPLIT_OPTIONS, "name")
    mixed = [f"--{name.replace('_', '-')}" for name in (*_SPLIT_OPTIONS, "name") if name in given]
    if mixed:
        raise click.UsageError(f"--preset {preset} fixes the split; leave out {', '.join(mixed)}")
    written = official_split(
        dataset, preset, output, board=board, overwrite=overwrite, progress=progress("leakage", None)
    )
    _echo_split(written.manifest, written.sha256, as_json, output)
    if not as_json and not written.full_size:
        click.echo(f"  not the full-size {preset} (a --scale version or other options): not the published fingerprint")


def _echo_split(manifest: SplitManifest, sha256: str, as_json: bool, path: Path | None = None) -> None:
    if as_json:
        print_json({"sha256": sha256, **{k: v for k, v in manifest.to_dict().items() if k != "parts"}})
        return
    if path is not None:
        click.echo(f"{path}: split {manifest.name} ({manifest.method}), sha256 {sha256}")
    else:
        click.echo(f"split {manifest.name} ({manifest.method}), sha256 {sha256}")
    click.echo(f"  dataset {manifest.dataset_name}, fingerprint {manifest.dataset_fingerprint}")
    for part in manifest.parts:
        click.echo(f"  {part.name:<8}{len(part.frame_uids)} frames from sessions {', '.join(part.sessions)}")
    if manifest.training_identity is not None:
        shared = "shared by every manifest with these train and val parts"
        click.echo(f"  training identity {manifest.training_identity} ({shared})")
    leakage = manifest.leakage
    if leakage is not None:
        click.echo(f"  {leakage.verdict}")
        click.echo(f"  near-duplicates: image space {leakage.near_duplicate_fraction:.1%}", nl=False)
        if leakage.has_shape:
            click.echo(
                f", shape space {leakage.shape_near_duplicate_fraction:.1%} "
                f"({leakage.shape_distance}, threshold {leakage.shape_threshold_mm:.3g} mm)"
            )
        else:
            click.echo(", shape space not measured (manifest 1.0)")


COMMANDS: list[click.Command] = [split]
