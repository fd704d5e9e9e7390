"""The leaderboard store: one SQLite file (``sqlite3``), WAL journal, a schema version table with migrations.

Every write is one ``BEGIN IMMEDIATE`` transaction. Concurrent writers wait on SQLite's busy
timeout and, past it, retry with backoff until ``retry_for_s`` runs out, so "database is locked"
never reaches the user; only a store held longer than that is refused, with what to do.
A store whose schema version is newer than this package knows is refused before anything is read.
"""

from __future__ import annotations

import contextlib
import json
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

from softprop_data.leaderboard.entries import TEXT_FIELDS, Entry
from softprop_data.leaderboard.errors import LeaderboardError, StoreBusyError, StoreVersionError

__all__ = ["DEFAULT_STORE", "SCHEMA_VERSION", "AddResult", "LeaderboardStore", "stored_entries"]

DEFAULT_STORE = Path("leaderboard") / "leaderboard.sqlite"
"""Relative to the current directory."""

_T = TypeVar("_T")

_MIGRATIONS: tuple[tuple[int, str, tuple[str, ...]], ...] = (
    (
        1,
        "entries: one row per scored submission",
        (
            """CREATE TABLE entries (
                id INTEGER PRIMARY KEY,
                method TEXT NOT NULL,
                authors TEXT NOT NULL,
                description TEXT NOT NULL,
                submission_sha256 TEXT NOT NULL,
                dataset_name TEXT NOT NULL,
                dataset_fingerprint TEXT NOT NULL,
                split_name TEXT NOT NULL,
                split_sha256 TEXT NOT NULL,
                part TEXT NOT NULL,
                metric_version TEXT NOT NULL,
                package_version TEXT NOT NULL,
                results_json TEXT NOT NULL,
                per_session_json TEXT NOT NULL,
                runtime_ms_per_frame REAL,
                hardware TEXT NOT NULL,
                submitted_utc TEXT NOT NULL,
                scored_utc TEXT NOT NULL,
                UNIQUE (submission_sha256, dataset_fingerprint, split_sha256)
            )""",
        ),
    ),
    (
        2,
        "entries_board: an index for one dataset and split's board",
        ("CREATE INDEX entries_board ON entries (dataset_fingerprint, split_sha256)",),
    ),
)
SCHEMA_VERSION = _MIGRATIONS[-1][0]
_COLUMNS = (*TEXT_FIELDS, "runtime_ms_per_frame")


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


class LeaderboardStore:
    """An open store. ``LeaderboardStore(path)`` creates or migrates it; ``create=False`` needs it to exist."""

    def __init__(
        self,
        path: str | os.PathLike[str] = DEFAULT_STORE,
        *,
        create: bool = True,
        busy_timeout_s: float = 5.0,
        retry_for_s: float = 120.0,
    ) -> None:
        self.path = Path(path)
        self.retry_for_s = retry_for_s
        if self.path.is_dir():
            raise LeaderboardError(f"{self.path}: is a folder; give the store's file, e.g. {DEFAULT_STORE}")
        if not create and not self.path.is_file():
            raise LeaderboardError(
                f"{self.path}: no leaderboard store here; add entries with softprop-data leaderboard submit "
                "(or import entries/), or give --store"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._connection = sqlite3.connect(self.path, timeout=busy_timeout_s, isolation_level=None)
        except sqlite3.Error as error:
            raise LeaderboardError(f"{self.path}: cannot open the store ({error}); check the path") from error
        try:
            self._retrying(self._prepare)
        except BaseException:
            self._connection.close()
            raise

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

    def _prepare(self) -> None:
        self._connection.execute("PRAGMA journal_mode=WAL")
        self._connection.execute("PRAGMA synchronous=NORMAL")
        if self._version(self._connection) == SCHEMA_VERSION:
            return  # up to date: no write lock needed just to read
        with self._transaction() as connection:
            version = self._version(connection, create=True)  # again, under the lock: another process may have won
            for number, description, statements in _MIGRATIONS:
                if number > version:
                    for statement in statements:
                        connection.execute(statement)
                    connection.execute(
                        "INSERT INTO schema_version VALUES (?, ?, ?, ?)",
                        (number, description, _now(), _package_version()),
                    )

    def _version(self, connection: sqlite3.Connection, *, create: bool = False) -> int:
        """The store's schema version (0 for an empty file); refuses other files and newer stores."""
        tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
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

    @property
    def schema_version(self) -> int:
        return int(self._connection.execute("SELECT MAX(version) FROM schema_version").fetchone()[0])

    # -- entries --------------------------------------------------------------------------

    def find(self, identity: tuple[str, str, str]) -> tuple[int, Entry] | None:
        """The stored entry of (submission sha256, dataset fingerprint, split sha256), if any."""
        rows = self._retrying(
            lambda: self._connection.execute(
                f"SELECT id, results_json, {', '.join(_COLUMNS)} FROM entries "
                "WHERE submission_sha256 = ? AND dataset_fingerprint = ? AND split_sha256 = ?",
                identity,
            ).fetchall()
        )
        return _entry_from_row(rows[0]) if rows else None

    def add(self, entry: Entry) -> AddResult:
        """Store ``entry`` in one transaction; a submission already on the board is not added twice."""
        return self.add_many([entry])[0]

    def add_many(self, entries: Sequence[Entry], *, replace: bool = False) -> list[AddResult]:
        """Store ``entries`` in one transaction (after deleting every entry, with ``replace``)."""

        def insert() -> list[int | None]:
            with self._transaction() as connection:
                if replace:
                    connection.execute("DELETE FROM entries")
                return [_insert(connection, entry) for entry in entries]

        results = []
        for entry, new_id in zip(entries, self._retrying(insert), strict=True):
            if new_id is not None:
                results.append(AddResult(entry, new_id, duplicate=False))
                continue
            found = self.find(entry.identity)
            if found is None:  # pragma: no cover - entries are never deleted outside a replace
                raise LeaderboardError(f"{self.path}: the entry conflicted with a row that is gone; submit again")
            results.append(AddResult(found[1], found[0], duplicate=True))
        return results

    def entries(self) -> list[tuple[int, Entry]]:
        """Every entry with its row id, oldest first."""
        rows = self._retrying(
            lambda: self._connection.execute(
                f"SELECT id, results_json, {', '.join(_COLUMNS)} FROM entries ORDER BY id"
            ).fetchall()
        )
        return [_entry_from_row(row) for row in rows]


def stored_entries(path: str | os.PathLike[str] = DEFAULT_STORE) -> list[Entry]:
    """Every entry of the store at ``path``, oldest first; the store must exist."""
    with LeaderboardStore(path, create=False) as store:
        return [entry for _, entry in store.entries()]


def _values(entry: Entry) -> Sequence[Any]:
    return [getattr(entry, column) for column in _COLUMNS]


def _insert(connection: sqlite3.Connection, entry: Entry) -> int | None:
    """The new row's id, or None where that submission is already stored."""
    cursor = connection.execute(
        f"INSERT INTO entries ({', '.join(_COLUMNS)}, results_json, per_session_json) "
        f"VALUES ({', '.join('?' * (len(_COLUMNS) + 2))}) "
        "ON CONFLICT (submission_sha256, dataset_fingerprint, split_sha256) DO NOTHING",
        (*_values(entry), json.dumps(entry.results, sort_keys=True), json.dumps(entry.per_session)),
    )
    return cursor.lastrowid if cursor.rowcount == 1 else None


def _entry_from_row(row: Sequence[Any]) -> tuple[int, Entry]:
    entry_id, results_json, *values = row
    fields = dict(zip(_COLUMNS, values, strict=True))
    return int(entry_id), Entry(**fields, results=json.loads(results_json))
