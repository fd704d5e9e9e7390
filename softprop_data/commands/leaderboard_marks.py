"""``leaderboard mark-reference``: a maintainer's command that flags stored entries as reference rows."""

from __future__ import annotations

from pathlib import Path

import click

from softprop_data.commands.common import json_option, print_json, store_option

__all__ = ["mark_reference_command"]


@click.command("mark-reference")
@click.argument("entries", nargs=-1, metavar="[ENTRY]...")
@click.option(
    "--entry-id",
    "entry_ids",
    type=click.IntRange(min=1),
    multiple=True,
    help="A store row id (as submit prints it: entry N); may be given more than once.",
)
@click.option("--unmark", is_flag=True, help="Clear the flag instead: the entries are reference rows no more.")
@store_option("The SQLite store whose entries to mark (it must exist; an older one is migrated).")
@json_option("Print the store, the flag and each chosen entry (id, file, method, version, changed) as JSON.")
def mark_reference_command(
    entries: tuple[str, ...], entry_ids: tuple[int, ...], unmark: bool, store: Path, as_json: bool
) -> None:
    """Mark stored entries as reference rows (the maintainers' baselines), by explicit identity, never by name.

    Each ENTRY is a published entries/*.json file (its submission, dataset, split, part and metric version
    find the stored row) or, where no such file exists, the name render gives it (show --json:
    entry_file). All are checked before anything is written, then set in one transaction; an entry
    already so is left as it is. A 1.1.0 entry is written as 1.2.0 from then on (the same file name):
    run leaderboard render to publish it. softprop-metrics/1.0 entries (format 1.0.0, frozen) are refused.

    For example, to mark the toy-v2 board's knn entry in a store rebuilt from git:

    \b
    softprop-data leaderboard import leaderboard/entries/ --replace
    softprop-data leaderboard mark-reference leaderboard/entries/sim-toy-seed22--toy-v2-official--knn--*.json
    softprop-data leaderboard render -o leaderboard/
    """
    from softprop_data.leaderboard.marks import mark_reference

    marked = mark_reference(store, entries, entry_ids, reference=not unmark)
    if as_json:
        rows = [item.to_dict() for item in marked]
        changed = sum(item.changed for item in marked)
        print_json({"store": str(store), "reference": not unmark, "changed": changed, "entries": rows})
        return
    done = "no longer a reference row" if unmark else "marked a reference row"
    kept = "already not a reference row, unchanged" if unmark else "already a reference row, unchanged"
    for item in marked:
        click.echo(f"{store}: entry {item.entry_id} ({item.file_name}): {done if item.changed else kept}")
    changed = sum(item.changed for item in marked)
    if changed:
        click.echo(f"{store}: {changed} changed; publish them with softprop-data leaderboard render --store {store}")
