"""``leaderboard mark-reference``: flag entries already in a store as reference rows (or not), chosen explicitly.

``leaderboard submit --reference`` marks a new entry; this marks one that is already stored (the v1 and v2
knn and rest entries, submitted before the flag existed and too costly to score again), never by its
method's name. An entry is chosen by one of:

- a published entry file (``leaderboard/entries/*.json``, a path to it): its identity (``Entry.identity``:
  submission sha256, dataset fingerprint, split sha256, part, metric version) finds the stored row;
- the canonical name render gives that file (``entries.entry_file_name``, as ``show --json`` prints it as
  ``entry_file``; ``.json`` may be left off), where no such file exists: the one stored entry of that name;
- its store row id (``entry_id``, as ``submit`` prints "entry N").

Every choice is resolved and checked before anything is written, then every flag is set in one
transaction (``LeaderboardStore.set_reference``); an entry that already has the flag is left as it is, so
marking twice changes nothing. A format 1.1.0 entry that becomes a reference row is format 1.2.0 from
then on (``reference`` true, ``viewer`` null), under the same published file name. A
``softprop-metrics/1.0`` entry is format 1.0.0, frozen as it was published with no ``reference`` field,
so it is refused; unmarking it changes nothing (it is no reference row).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from softprop_data.errors import UsageError
from softprop_data.leaderboard.entries import Entry, entry_file_name, read_entry_file
from softprop_data.leaderboard.errors import EntryError
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.leaderboard.versions import LEGACY_METRIC_VERSION, is_legacy

__all__ = ["Marked", "mark_reference"]

PathLike = str | os.PathLike[str]
_CHOOSE = "give a published entries/*.json file, its name (leaderboard show --json: entry_file) or --entry-id N"


@dataclass(frozen=True)
class Marked:
    """A chosen entry as stored now; ``changed`` when this call set or cleared its flag."""

    entry_id: int
    entry: Entry
    changed: bool

    @property
    def file_name(self) -> str:
        """Its published file's name (``entries/<name>``), which marking never changes."""
        return entry_file_name(self.entry)

    def to_dict(self) -> dict[str, Any]:
        """What ``mark-reference --json`` prints of it."""
        entry = self.entry
        return {
            "id": self.entry_id,
            "file": self.file_name,
            "method": entry.method,
            "dataset": entry.dataset_name,
            "split": entry.split_name,
            "part": entry.part,
            "metric_version": entry.metric_version,
            "version": entry.version,
            "reference": entry.reference,
            "changed": self.changed,
        }


def mark_reference(
    store: PathLike, entries: Sequence[PathLike] = (), entry_ids: Sequence[int] = (), *, reference: bool = True
) -> list[Marked]:
    """Set (``reference``) or clear the reference flag of the chosen stored entries, in one transaction.

    ``entries``: published entry files or their names; ``entry_ids``: store row ids (see the module doc).
    Refuses, before writing anything, an entry the store lacks and a softprop-metrics/1.0 entry to mark.
    """
    if not entries and not entry_ids:
        raise UsageError(f"{store}: no entry chosen; {_CHOOSE}")
    with LeaderboardStore(store, create=False) as opened:
        chosen = _choose(opened, entries, entry_ids)
        for where, entry in chosen.values():
            if reference and is_legacy(entry.metric_version):
                raise EntryError(_legacy_refusal(where))
        changing = {entry_id for entry_id, (_, entry) in chosen.items() if entry.reference != reference}
        marked = {  # as it will be read back: checked against its new format's schema before anything is written
            entry_id: dataclasses.replace(entry, reference=reference).checked(where) if entry_id in changing else entry
            for entry_id, (where, entry) in chosen.items()
        }
        opened.set_reference([(entry_id, chosen[entry_id][1]) for entry_id in sorted(changing)], reference)
    return [Marked(entry_id, entry, entry_id in changing) for entry_id, entry in marked.items()]


def _legacy_refusal(where: str) -> str:
    return (
        f"{where}: a {LEGACY_METRIC_VERSION} entry is entry format 1.0.0, frozen as it was published with no "
        "reference field, so it cannot be marked a reference row; mark the method's softprop-metrics/1.1 entry "
        "on the same dataset and split instead, or score its predictions again (leaderboard submit --reference)"
    )


def _choose(
    opened: LeaderboardStore, entries: Iterable[PathLike], entry_ids: Iterable[int]
) -> dict[int, tuple[str, Entry]]:
    """Row id to (how the entry was named, the entry), in the order given; the same entry twice is one."""
    chosen: dict[int, tuple[str, Entry]] = {}
    for given in entries:
        entry_id, where, entry = _by_file(opened, Path(given))
        chosen.setdefault(entry_id, (where, entry))
    for entry_id in entry_ids:
        found = opened.entry(entry_id)
        if found is None:
            raise EntryError(f"{opened.path}: no entry {entry_id} in the store; {_CHOOSE}")
        chosen.setdefault(entry_id, (f"{opened.path}: entry {entry_id} ({found.method[:40]!r})", found))
    return chosen


def _by_file(opened: LeaderboardStore, path: Path) -> tuple[int, str, Entry]:
    """The stored entry of an entry file (by its identity), or of a published file name where no such file is."""
    if path.exists():
        wanted = read_entry_file(path)
        found = opened.find(wanted.identity)
        if found is None:
            raise EntryError(
                f"{path}: entry {wanted.method[:40]!r} (submission {wanted.submission_sha256[:12]}…, "
                f"{wanted.metric_version}) is not in the store {opened.path}; import its folder first "
                f"(softprop-data leaderboard import FOLDER --store {opened.path})"
            )
        return found[0], str(path), found[1]
    if len(path.parts) != 1:
        raise EntryError(f"{path}: no such entry file; {_CHOOSE}")
    name = path.name if path.name.endswith(".json") else f"{path.name}.json"
    named = [(entry_id, entry) for entry_id, entry in opened.entries() if entry_file_name(entry) == name]
    if not named:
        raise EntryError(f"{path}: no entry of the store {opened.path} publishes as {name}; {_CHOOSE}")
    if len(named) > 1:
        ids = ", ".join(str(entry_id) for entry_id, _ in named)
        raise EntryError(f"{path}: entries {ids} of the store {opened.path} publish as {name}; give --entry-id N")
    return named[0][0], f"{opened.path}: entry {named[0][0]} ({name})", named[0][1]
