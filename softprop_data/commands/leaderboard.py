"""Commands: ``leaderboard submit|show|render|import|mark-reference`` and ``export-public`` (hidden test labels)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from softprop_data.commands.common import (
    INPUT_FILE,
    OUTPUT_FILE,
    OUTPUT_FOLDER,
    json_option,
    overwrite_option,
    part_option,
    print_json,
    progress,
    split_option,
    store_option,
    workers_option,
)
from softprop_data.commands.leaderboard_marks import mark_reference_command

if TYPE_CHECKING:
    from softprop_data.leaderboard.entries import Entry

__all__ = ["COMMANDS"]

_metric_option = click.option(
    "--metric",
    help="NAME.STATISTIC to rank every board by (lower is better, higher for fscore/precision/recall). "
    "Default: visible_hausdorff_mm.mean on softprop-metrics/1.1 boards, hausdorff_mm.mean on 1.0 boards.",
)


@click.group("leaderboard")
def leaderboard() -> None:
    """Rank re-scored submissions: submit, show, render the published pages, import them back, mark reference rows."""


@leaderboard.command("submit")
@click.argument("dataset", type=INPUT_FILE)
@split_option(help="The split manifest.")
@click.option("--submission", type=INPUT_FILE, required=True, help="The predictions (softprop-submission HDF5).")
@click.option("--method", required=True, help="The method's name on the board.")
@click.option("--authors", default="", help="Who made the method.")
@click.option("--description", default="", help="One or two sentences about the method.")
@click.option("--labels", type=INPUT_FILE, help="labels.h5 of a public DATASET (from export-public).")
@click.option(
    "--reference", is_flag=True, help="Mark the entry a reference row (the maintainers' baselines: knn, rest)."
)
@part_option("The split part to score.")
@workers_option("Scoring threads.")
@store_option(written=True)
@json_option(
    "Print the stored entry as JSON, with id and duplicate; its viewer's clouds are left out (the store and "
    "render's viewers/*.js hold them): per frame its pick, uid, session, view, Hausdorff and points per side, "
    "and the viewer data's bytes and sha256."
)
def submit_command(
    dataset: Path,
    split_path: Path,
    submission: Path,
    method: str,
    authors: str,
    description: str,
    labels: Path | None,
    reference: bool,
    part: str,
    workers: int,
    store: Path,
    as_json: bool,
) -> None:
    """Score SUBMISSION again on DATASET's split and add it to the board (a results file is never proof).

    The entry keeps its three worst test frames and its median one, downsampled, for the page's viewer.
    """
    from softprop_data.leaderboard.entries import entry_summary
    from softprop_data.leaderboard.ranking import default_metric, metric_value
    from softprop_data.leaderboard.submit import submit

    if not method.strip():
        raise click.BadParameter("give the method a name", param_hint="--method")
    added = submit(
        dataset,
        split_path,
        submission,
        method=method,
        authors=authors,
        description=description,
        labels=labels,
        store=store,
        part=part,
        workers=workers,
        progress=progress("score", None),
        reference=reference,
    )
    entry = added.entry
    if as_json:
        print_json({"id": added.entry_id, "duplicate": added.duplicate, **entry_summary(entry)})
    elif added.duplicate:
        click.echo(
            f"{submission}: already on the board as entry {added.entry_id} ({entry.method}, "
            f"{entry.dataset_name} / {entry.split_name}); not counted twice"
        )
    else:
        ranked_by = default_metric(entry.metric_version)  # what the board ranks by, not only the plain mean
        floor = metric_value(entry.board_floor["metrics"], ranked_by) if entry.board_floor else None
        click.echo(
            f"{store}: entry {added.entry_id}, {entry.method} on {entry.dataset_name} / {entry.split_name}: "
            f"{ranked_by} {_number(metric_value(entry.results, ranked_by))} mm ({entry.metric_version})"
            + ("" if floor is None else f"; the board's floor (oracle, not ranked) {floor:.3f} mm")
        )


@leaderboard.command("show")
@click.option("--dataset", help="Only this dataset (its name or a fingerprint prefix).")
@click.option("--split", help="Only this split (its name or a sha256 prefix).")
@_metric_option
@store_option()
@json_option("Print a list of entries, best first, with their scores.")
def show(dataset: str | None, split: str | None, metric: str | None, store: Path, as_json: bool) -> None:
    """Print the ranked boards, one per dataset, split, part and metric version (ties: docs/leaderboard.md).

    The store is only read. The boards come in the page's groups: v3 first, then v2, legacy (v1 and
    every softprop-metrics/1.0 board), other; reference rows say "(reference)" after the method. Each
    board shows its floor row (the oracle, never ranked) or says why it has none; 1.0 boards are
    labelled. An entry that breaks the entry schema is left out of the boards, with one warning line
    for each. --json keeps the ranking's order (newest metric version first).
    """
    from softprop_data.leaderboard.groups import grouped
    from softprop_data.leaderboard.ranking import boards
    from softprop_data.leaderboard.store import read_store
    from softprop_data.leaderboard.versions import FLOOR_LABEL

    stored = read_store(store)
    for problem in stored.invalid:
        click.echo(f"warning: {problem}; left out of the board", err=True)
    made = boards(stored.entries, metric, dataset=dataset, split=split)
    if as_json:
        print_json([shown for board in made for shown in board.to_dicts()])
        return
    if not made:
        click.echo(f"{store}: no entries" + (" match" if dataset or split else ""))
    for board in (board for group in grouped(made) for board in group.boards):
        click.echo(f"{board.title} (dataset {board.dataset_fingerprint[:12]}…, split {board.split_sha256[:12]}…)")
        for note in (board.version_label, board.metric_note, board.floor_note):
            if note:
                click.echo(f"  {note}")
        click.echo(f"  {'rank':>4}  {'method':<28}{board.metric:>26}{'chamfer_mm.mean':>18}  authors")
        for ranked in board.ranked:
            chamfer = ranked.entry.results.get("chamfer_mm", {}).get("mean")
            rank = "—" if ranked.rank is None else str(ranked.rank)
            row = f"  {rank:>4}  {_method(ranked.entry):<28}{_number(ranked.value):>26}{_number(chamfer):>18}"
            click.echo(f"{row}  {ranked.entry.authors}")
        if board.floor is not None:
            chamfer = board.floor_value("chamfer_mm.mean")
            click.echo(f"  {'—':>4}  {FLOOR_LABEL:<28}{_number(board.floor_value()):>26}{_number(chamfer):>18}")


def _number(value: float | None) -> str:
    return "—" if value is None else f"{value:.4f}"


def _method(entry: Entry) -> str:
    """The method in show's column (27 characters), a reference row's with " (reference)" kept whole."""
    mark = " (reference)" if entry.reference else ""
    return entry.method[: 27 - len(mark)] + mark


@leaderboard.command("render")
@click.option(
    "-o",
    "--output",
    type=OUTPUT_FOLDER,
    default=Path("leaderboard"),
    show_default=True,
    help="Folder for README.md, index.html, entries/ and viewers/.",
)
@_metric_option
@store_option()
@overwrite_option("Replace README.md, index.html, entries/ and viewers/ even where render did not write them.")
def render(output: Path, metric: str | None, store: Path, overwrite: bool) -> None:
    """Write README.md, index.html, one entries/*.json per entry and its viewers/*.js (the store is only read).

    OUTPUT's other files are left alone; a README.md, index.html, entries/ or viewers/ file that an
    earlier render did not write is refused unless --overwrite. Open OUTPUT/index.html in a browser.
    """
    from softprop_data.leaderboard.render import write_board
    from softprop_data.leaderboard.store import older_store_note, stored_entries

    note = older_store_note(store)
    if note:
        click.echo(f"warning: {note}", err=True)
    written = write_board(stored_entries(store), output, metric, overwrite=overwrite)
    viewers = sum(path.parent.name == "viewers" for path in written)
    click.echo(f"{output}: README.md, index.html, {len(written) - 2 - viewers} entries/*.json, {viewers} viewers/*.js")


@leaderboard.command("import")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--replace", is_flag=True, help="Delete the store's entries first: it then holds exactly FOLDER's.")
@store_option(written=True)
@json_option("Print the counts as JSON.")
def import_command(folder: Path, replace: bool, store: Path, as_json: bool) -> None:
    """Rebuild the store from published entries/*.json (a maintainer's tool; submissions go through submit)."""
    from softprop_data.leaderboard.submit import import_entries

    summary = import_entries(folder, store=store, replace=replace)
    if as_json:
        print_json({"added": summary.added, "duplicates": summary.duplicates, "removed": summary.removed})
        return
    click.echo(
        f"{store}: {summary.added} entries added from {folder}, {summary.duplicates} already there"
        + (f", {summary.removed} removed first" if replace else "")
    )


@click.command("export-public")
@click.argument("dataset", type=INPUT_FILE)
@split_option(help="The split manifest.")
@click.option("-o", "--output", type=OUTPUT_FILE, required=True, help="The public file to write.")
@click.option("--labels-out", type=OUTPUT_FILE, required=True, help="The labels file to write.")
@part_option("The split part whose clouds are hidden.")
@overwrite_option("Replace the outputs if they exist.")
@json_option("Print what was written as JSON.")
def export_public_command(
    dataset: Path, split_path: Path, output: Path, labels_out: Path, part: str, overwrite: bool, as_json: bool
) -> None:
    """Write DATASET without the clouds of the split's --part, test and dropped frames; --part's apart as labels."""
    from softprop_data.leaderboard.public import export_public

    if output.resolve() == labels_out.resolve():
        raise click.UsageError("-o and --labels-out must be two different files")
    written = export_public(
        dataset, split_path, output, labels_out, part=part, overwrite=overwrite, progress=progress("export", None)
    )
    if as_json:
        print_json(
            {
                "public": str(written.public),
                "labels": str(written.labels),
                "hidden_frames": written.hidden_frames,
                "labelled_frames": written.labelled_frames,
                "dataset_fingerprint": written.dataset_fingerprint,
                "public_fingerprint": written.public_fingerprint,
            }
        )
        return
    click.echo(
        f"{written.public}: public file, {written.hidden_frames} frames without clouds (the {part} part and every "
        f"held-out part); {written.labels}: the labels of the {written.labelled_frames} {part} frames "
        f"(dataset {written.dataset_fingerprint[:12]}…)"
    )


leaderboard.add_command(mark_reference_command)

COMMANDS: list[click.Command] = [leaderboard, export_public_command]
