"""The leaderboard store: one SQLite file (``sqlite3``), WAL journal, a schema version table with migrations.

Every write is one ``BEGIN IMMEDIATE`` transaction. Concurrent writers wait on SQLite's busy
timeout and, past it, retry with backoff until ``retry_for_s`` runs out, so "database is locked"
never reaches the user; only a store held longer than that is refused, with what to do.
A store whose schema version is newer than this package knows is refused before anything is read.

``show`` and ``render`` open the store read-only (``read_only=True``): SQLite's ``mode=ro``, or
``immutable=1`` for a WAL store with no ``-wal`` file (all of it is in the main file, and ``mode=ro``
would leave ``-wal`` and ``-shm`` files behind) and as the fallback where ``mode=ro`` cannot open
(a WAL store on read-only media). Reading never creates, fills, migrates or switches a file to WAL,
so an empty file or a foreign SQLite file is refused byte-identical. A writer checks that a file is
a store before it switches it to WAL, and removes a store file it created if it then fails.
Every entry read back is checked against its version's entry schema (``Entry.from_dict``).
The tables and their migrations are ``store_schema``'s; a writer migrates an older store, a reader
reads it as it is (a store before version 3 holds 1.0 entries only, without the floor columns; one
before version 4 has no reference rows and no viewer frames: ``opened_version`` tells the caller).
"""

from __future__ import annotations

import contextlib
import os
import random
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from softprop_data.leaderboard.entries import ENTRY_FORMAT, Entry, EntryIdentity
from softprop_data.leaderboard.errors import EntryError, LeaderboardError, StoreBusyError, StoreVersionError
from softprop_data.leaderboard.store_schema import (
    COLUMNS,
    FLOOR_COLUMNS,
    FLOOR_SCHEMA_VERSION,
    MIGRATIONS,
    VIEWER_COLUMNS,
    VIEWER_DEFAULTS,
    VIEWER_SCHEMA_VERSION,
)
from softprop_data.leaderboard.store_schema import SCHEMA_VERSION as SCHEMA_VERSION
from softprop_data.leaderboard.versions import entry_version, is_legacy
from softprop_data.textio import dumps_strict, parse_json_text

__all__ = [
    "DEFAULT_STORE",
    "SCHEMA_VERSION",
    "AddResult",
    "LeaderboardStore",
    "StoredEntries",
    "older_store_note",
    "read_store",
    "stored_entries",
]

DEFAULT_STORE = Path("leaderboard") / "leaderboard.sqlite"
"""Relative to the current directory."""

_T = TypeVar("_T")

_ROW_REMEDY = "rebuild the store from the published entries/ with softprop-data leaderboard import --replace"
_IDENTITY = "submission_sha256 = ? AND dataset_fingerprint = ? AND split_sha256 = ? AND part = ? AND metric_version = ?"
"""An entry's identity (``Entry.identity``) as a WHERE clause."""


@dataclass(frozen=True)
class AddResult:
    """The stored entry; ``duplicate`` when that submission was already on the board (nothing added)."""

    entry: Entry
    entry_id: int
    duplicate: bool


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _package_version() -> str:
    from softprop_data import __version__

    return __version__


def _is_busy(error: sqlite3.OperationalError) -> bool:
    text = str(error).lower()
    return "locked" in text or "busy" in text


_SQLITE_MAGIC = b"SQLite format 3\x00"
_WAL_FORMAT = 2  # header bytes 18 and 19 (write and read format): 1 rollback journal, 2 WAL


def _header(path: Path) -> bytes:
    """The first 100 bytes of the store; an empty file or any other file is not a store."""
    try:
        with path.open("rb") as handle:
            header = handle.read(100)
    except OSError as error:
        raise LeaderboardError(f"{path}: cannot read the store ({error.strerror or error}); check the path") from None
    if not header:
        raise LeaderboardError(
            f"{path}: an empty file, not a leaderboard store; give the store that leaderboard submit wrote"
        )
    if not header.startswith(_SQLITE_MAGIC):
        raise LeaderboardError(f"{path}: not a leaderboard store (not an SQLite file); give another --store path")
    return header


def _read_only_uri(path: Path, mode: str) -> str:
    return f"{path.resolve().as_uri()}?{mode}"


def _connect_read_only(path: Path, timeout: float) -> sqlite3.Connection:
    """A connection that cannot write: ``mode=ro``, else ``immutable=1`` (see the module doc)."""
    header = _header(path)
    wal_without_log = header[18] == _WAL_FORMAT and not path.with_name(path.name + "-wal").exists()
    modes = ["immutable=1"] if wal_without_log else ["mode=ro", "immutable=1"]
    for mode in modes[:-1]:
        try:
            return _probe(_read_only_uri(path, mode), timeout)
        except sqlite3.OperationalError as error:
            if "unable to open" not in str(error):
                raise
    return _probe(_read_only_uri(path, modes[-1]), timeout)


def _probe(uri: str, timeout: float) -> sqlite3.Connection:
    """A connection to ``uri`` that has read the schema once (SQLite opens lazily)."""
    connection = sqlite3.connect(uri, uri=True, timeout=timeout, isolation_level=None)
    try:
        connection.execute("SELECT name FROM sqlite_master LIMIT 1").fetchall()
    except BaseException:
        connection.close()
        raise
    return connection


def _is_empty(path: Path) -> bool:
    try:
        return path.stat().st_size == 0
    except OSError:
        return False


def _remove_store_files(path: Path) -> None:
    for suffix in ("", "-wal", "-shm", "-journal"):
        with contextlib.suppress(OSError):
            path.with_name(path.name + suffix).unlink()


class LeaderboardStore:
    """An open store. ``LeaderboardStore(path)`` creates or migrates it; ``create=False`` needs it to exist.

    ``read_only=True`` (for ``show`` and ``render``) needs it to exist and never writes to it.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] = DEFAULT_STORE,
        *,
        create: bool = True,
        read_only: bool = False,
        busy_timeout_s: float = 5.0,
        retry_for_s: float = 120.0,
    ) -> None:
        self.path = Path(path)
        self.retry_for_s = retry_for_s
        self.read_only = read_only
        if self.path.is_dir():
            raise LeaderboardError(f"{self.path}: is a folder; give the store's file, e.g. {DEFAULT_STORE}")
        if self.path.exists() and not self.path.is_file():
            raise LeaderboardError(f"{self.path}: not a regular file (a FIFO or device); give the store's file")
        if (read_only or not create) and not self.path.is_file():
            raise LeaderboardError(
                f"{self.path}: no leaderboard store here; add entries with softprop-data leaderboard submit "
                "(or import entries/), or give --store"
            )
        created = not self.path.exists()
        self._connection = self._connect(busy_timeout_s)
        try:
            self._retrying(self._check_readable if read_only else self._prepare)
            self._opened_version = self._retrying(lambda: self._version(self._connection))
        except BaseException:
            self._connection.close()
            if created and _is_empty(self.path):  # nothing was committed to the file this process made
                _remove_store_files(self.path)
            raise

    def _connect(self, busy_timeout_s: float) -> sqlite3.Connection:
        try:
            if self.read_only:
                return self._retrying(lambda: _connect_read_only(self.path, busy_timeout_s))
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return sqlite3.connect(self.path, timeout=busy_timeout_s, isolation_level=None)
        except (OSError, sqlite3.Error) as error:
            detail = error.strerror if isinstance(error, OSError) and error.strerror else error
            raise LeaderboardError(f"{self.path}: cannot open the store ({detail}); check the path") from None

    # -- plumbing -------------------------------------------------------------------------

    def __enter__(self) -> LeaderboardStore:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._connection.close()

    def _retrying(self, work: Callable[[], _T]) -> _T:
        """Run ``work``; while another process holds the lock, wait and try again until the deadline."""
        deadline = time.monotonic() + self.retry_for_s
        pause = 0.05
        while True:
            try:
                return work()
            except sqlite3.OperationalError as error:
                if not _is_busy(error):
                    raise LeaderboardError(f"{self.path}: {error}; check the store file") from error
                if time.monotonic() + pause > deadline:
                    raise StoreBusyError(
                        f"{self.path}: other processes kept the store locked for over {self.retry_for_s:g} s; "
                        "try again when they finish"
                    ) from error
            except sqlite3.DatabaseError as error:
                raise LeaderboardError(
                    f"{self.path}: not a leaderboard store ({error}); give another --store path"
                ) from error
            time.sleep(pause * (0.5 + random.random()))
            pause = min(pause * 2, 1.0)

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        self._connection.execute("BEGIN IMMEDIATE")
        try:
            yield self._connection
        except BaseException:
            if self._connection.in_transaction:
                self._connection.execute("ROLLBACK")
            raise
        self._connection.execute("COMMIT")

    # -- schema ---------------------------------------------------------------------------

    def _check_readable(self) -> None:
        """A read-only store must already be one: its entries table exists and its version is not newer."""
        if self._version(self._connection) == 0 or "entries" not in self._tables(self._connection):
            raise LeaderboardError(
                f"{self.path}: an SQLite file with no leaderboard entries table, not a leaderboard store; "
                "give the store that leaderboard submit wrote"
            )

    def _prepare(self) -> None:
        """Create or migrate the schema, then switch to WAL: a foreign file is refused before either.

        The schema comes first so that a new store goes from empty to complete in one commit; a reader
        never finds a store file without its tables.
        """
        if self._version(self._connection) != SCHEMA_VERSION:
            self._migrate()
        self._connection.execute("PRAGMA journal_mode=WAL")
        self._connection.execute("PRAGMA synchronous=NORMAL")

    def _migrate(self) -> None:
        with self._transaction() as connection:
            version = self._version(connection, create=True)  # again, under the lock: another process may have won
            for number, description, statements in MIGRATIONS:
                if number <= version:
                    continue
                for statement in statements:
                    connection.execute(statement)
                connection.execute(
                    "INSERT INTO schema_version VALUES (?, ?, ?, ?)", (number, description, _now(), _package_version())
                )

    def _version(self, connection: sqlite3.Connection, *, create: bool = False) -> int:
        """The store's schema version (0 for an empty file); refuses other files and newer stores."""
        tables = self._tables(connection)
        if "schema_version" not in tables:
            if tables:
                raise LeaderboardError(
                    f"{self.path}: an SQLite file but not a leaderboard store (tables {sorted(tables)}); "
                    "give another --store path"
                )
            if create:
                connection.execute(
                    "CREATE TABLE schema_version (version INTEGER PRIMARY KEY, description TEXT NOT NULL, "
                    "applied_utc TEXT NOT NULL, package_version TEXT NOT NULL)"
                )
            return 0
        version = int(connection.execute("SELECT MAX(version) FROM schema_version").fetchone()[0] or 0)
        if version > SCHEMA_VERSION:
            raise StoreVersionError(
                f"{self.path}: store schema version {version} was written by a newer softprop-data "
                f"(this {_package_version()} reads up to {SCHEMA_VERSION}); upgrade softprop-data"
            )
        return version

    @staticmethod
    def _tables(connection: sqlite3.Connection) -> set[str]:
        return {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}

    @property
    def opened_version(self) -> int:
        """The schema version the store had when opened (a reader never migrates it)."""
        return self._opened_version

    @property
    def schema_version(self) -> int:
        return int(self._connection.execute("SELECT MAX(version) FROM schema_version").fetchone()[0])

    # -- entries --------------------------------------------------------------------------

    def _rows(self, where: str = "", parameters: Sequence[str | int] = ()) -> list[Sequence[Any]]:
        # a store older than version 3, opened read-only, has no floor columns: it holds 1.0 entries only
        floors = FLOOR_COLUMNS if self._opened_version >= FLOOR_SCHEMA_VERSION else ("NULL",) * len(FLOOR_COLUMNS)
        viewers = VIEWER_COLUMNS if self._opened_version >= VIEWER_SCHEMA_VERSION else VIEWER_DEFAULTS
        names = ", ".join((*COLUMNS, *floors, *viewers))
        query = f"SELECT id, results_json, {names} FROM entries {where} ORDER BY id"
        return self._retrying(lambda: self._connection.execute(query, parameters).fetchall())

    def find(self, identity: EntryIdentity) -> tuple[int, Entry] | None:
        """The stored entry of (submission sha256, dataset fingerprint, split sha256, part, metric version)."""
        rows = self._rows(f"WHERE {_IDENTITY}", identity)
        return _entry_from_row(rows[0], self.path) if rows else None

    def entry(self, entry_id: int) -> Entry | None:
        """The stored entry of row ``entry_id`` (the id ``submit`` prints), checked; None where there is none."""
        rows = self._rows("WHERE id = ?", (entry_id,))
        return _entry_from_row(rows[0], self.path)[1] if rows else None

    def set_reference(self, chosen: Sequence[tuple[int, Entry]], reference: bool) -> None:
        """Set the ``reference`` flag of the ``chosen`` rows (row id, the entry read from it) in one transaction.

        A row that no longer holds that entry (another process replaced the store meanwhile) is refused, and
        then no row changes.
        """

        def update() -> None:
            with self._transaction() as connection:
                for entry_id, entry in chosen:
                    cursor = connection.execute(
                        f"UPDATE entries SET reference = ? WHERE id = ? AND {_IDENTITY}",
                        (int(reference), entry_id, *entry.identity),
                    )
                    if cursor.rowcount != 1:
                        raise LeaderboardError(
                            f"{self.path}: entry {entry_id} ({entry.method[:40]!r}) changed while it was being "
                            "marked (another process wrote the store); nothing was changed: run the command again"
                        )

        self._retrying(update)

    def board(self, key: tuple[str, str, str, str]) -> list[Entry]:
        """Every entry on the board (dataset fingerprint, split sha256, part, metric version), oldest first."""
        where = "WHERE dataset_fingerprint = ? AND split_sha256 = ? AND part = ? AND metric_version = ?"
        return [_entry_from_row(row, self.path)[1] for row in self._rows(where, key)]

    def add(self, entry: Entry) -> AddResult:
        """Store ``entry`` in one transaction; a submission already on the board is not added twice."""
        return self.add_many([entry])[0]

    def add_many(self, entries: Sequence[Entry], *, replace: bool = False) -> list[AddResult]:
        """Store ``entries`` in one transaction (after deleting every entry, with ``replace``).

        Every entry is checked against the entry schema first; one that fails is refused and none is stored.
        """
        checked = [entry.checked(f"{self.path}: the new entry {entry.method!r}") for entry in entries]

        def insert() -> list[int | None]:
            with self._transaction() as connection:
                if replace:
                    connection.execute("DELETE FROM entries")
                return [_insert(connection, entry) for entry in checked]

        results = []
        for entry, new_id in zip(checked, self._retrying(insert), strict=True):
            if new_id is not None:
                results.append(AddResult(entry, new_id, duplicate=False))
                continue
            found = self.find(entry.identity)
            if found is None:  # pragma: no cover - entries are never deleted outside a replace
                raise LeaderboardError(f"{self.path}: the entry conflicted with a row that is gone; submit again")
            results.append(AddResult(found[1], found[0], duplicate=True))
        return results

    def entries(self) -> list[tuple[int, Entry]]:
        """Every entry with its row id, oldest first; a row that breaks the entry schema is refused (EntryError)."""
        return [_entry_from_row(row, self.path) for row in self._rows()]

    def checked_entries(self) -> StoredEntries:
        """Every entry that passes the entry schema, and one line for each row that does not."""
        entries, invalid = [], []
        for row in self._rows():
            try:
                entries.append(_entry_from_row(row, self.path)[1])
            except EntryError as error:
                invalid.append(str(error))
        return StoredEntries(entries, invalid)


@dataclass(frozen=True)
class StoredEntries:
    """A store's valid entries, oldest first, and a one-line reason for each row left out."""

    entries: list[Entry]
    invalid: list[str]


def stored_entries(path: str | os.PathLike[str] = DEFAULT_STORE) -> list[Entry]:
    """Every entry of the store at ``path``, oldest first, read read-only; a row that breaks the schema is refused."""
    with LeaderboardStore(path, read_only=True) as store:
        return [entry for _, entry in store.entries()]


def older_store_note(path: str | os.PathLike[str] = DEFAULT_STORE) -> str | None:
    """What ``render`` says of a store from before viewers (schema version 4), read read-only; None for a newer one."""
    with LeaderboardStore(path, read_only=True) as store:
        version = store.opened_version
    if version >= VIEWER_SCHEMA_VERSION:
        return None
    return (
        f"{path}: store schema version {version}, from before entries kept their frames: its entries render without "
        "viewers and reference marks; any leaderboard submit or import migrates it, and entries submitted again "
        "carry their frames"
    )


def read_store(path: str | os.PathLike[str] = DEFAULT_STORE) -> StoredEntries:
    """The valid entries of the store at ``path`` and the rows left out, read read-only (for ``show``)."""
    with LeaderboardStore(path, read_only=True) as store:
        return store.checked_entries()


def _values(entry: Entry) -> Sequence[Any]:
    floor = None if entry.board_floor is None else dumps_strict(entry.board_floor, sort_keys=True)
    viewer = None if entry.viewer is None else dumps_strict(entry.viewer, sort_keys=True)
    return [
        *(getattr(entry, column) for column in COLUMNS),
        entry.scoring_fingerprint,
        floor,
        int(entry.reference),
        viewer,
    ]


def _insert(connection: sqlite3.Connection, entry: Entry) -> int | None:
    """The new row's id, or None where that submission is already on that board."""
    names = (*COLUMNS, *FLOOR_COLUMNS, *VIEWER_COLUMNS, "results_json", "per_session_json")
    cursor = connection.execute(
        f"INSERT INTO entries ({', '.join(names)}) VALUES ({', '.join('?' * len(names))}) "
        "ON CONFLICT (submission_sha256, dataset_fingerprint, split_sha256, part, metric_version) DO NOTHING",
        (*_values(entry), dumps_strict(entry.results, sort_keys=True), dumps_strict(entry.per_session)),
    )
    return cursor.lastrowid if cursor.rowcount == 1 else None


def _entry_from_row(row: Sequence[Any], store: Path) -> tuple[int, Entry]:
    """The row as an entry, checked against its version's entry schema; ``EntryError`` names the store, row, method."""
    entry_id, results_json, *values = row
    fields = dict(zip((*COLUMNS, *FLOOR_COLUMNS, *VIEWER_COLUMNS), values, strict=True))
    where = f"{store}: entry {entry_id} ({str(fields.get('method'))[:40]!r})"
    results = _json_column(results_json, "results_json", where)
    scoring, floor_json = fields.pop("scoring_fingerprint"), fields.pop("board_floor_json")
    reference, viewer_json = bool(fields.pop("reference")), fields.pop("viewer_json")
    extended = reference or viewer_json is not None
    document = {"format": ENTRY_FORMAT, "version": entry_version(str(fields["metric_version"]), extended), **fields}
    if not is_legacy(str(fields["metric_version"])):
        floor = None if floor_json is None else _json_column(floor_json, "board_floor_json", where)
        document.update(scoring_fingerprint=scoring, board_floor=floor)
        if extended:
            viewer = None if viewer_json is None else _json_column(viewer_json, "viewer_json", where)
            document.update(reference=reference, viewer=viewer)
    return int(entry_id), Entry.from_dict({**document, "results": results}, where, _ROW_REMEDY)


def _json_column(text: Any, column: str, where: str) -> Any:
    if not isinstance(text, str):
        raise EntryError(f"{where}: {column} is not text; {_ROW_REMEDY}")
    return parse_json_text(text, source=where, what=column, error=EntryError)
