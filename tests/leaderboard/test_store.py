"""The SQLite store: WAL, migrations, newer stores refused, duplicates kept once, locks waited out."""

from __future__ import annotations

import re
import sqlite3
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from leaderboard.board_builders import CURRENT, LEGACY, fake_entry

from softprop_data.cli import main
from softprop_data.leaderboard.errors import LeaderboardError, StoreBusyError, StoreVersionError
from softprop_data.leaderboard.store import SCHEMA_VERSION, LeaderboardStore


def test_a_new_store_uses_wal_and_records_its_schema_version(tmp_path: Path) -> None:
    with LeaderboardStore(tmp_path / "board" / "lb.sqlite") as store:
        assert store.schema_version == SCHEMA_VERSION
    connection = sqlite3.connect(tmp_path / "board" / "lb.sqlite")
    assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    versions = [row[0] for row in connection.execute("SELECT version FROM schema_version ORDER BY version")]
    assert versions == list(range(1, SCHEMA_VERSION + 1))


def test_an_older_store_is_migrated_and_keeps_its_entries(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    with LeaderboardStore(path) as store:
        store.add(fake_entry("knn", 5.0))
    connection = sqlite3.connect(path)
    connection.execute("DROP INDEX entries_board")
    connection.execute("DELETE FROM schema_version WHERE version > 1")
    connection.commit()
    connection.close()
    with LeaderboardStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION
        assert [entry.method for _, entry in store.entries()] == ["knn"]
    indexes = sqlite3.connect(path).execute("SELECT name FROM sqlite_master WHERE type = 'index'").fetchall()
    assert ("entries_board",) in indexes


def _make_newer(path: Path) -> None:
    LeaderboardStore(path).close()
    connection = sqlite3.connect(path)
    connection.execute("INSERT INTO schema_version VALUES (99, 'from the future', '2099-01-01T00:00:00Z', '9.0')")
    connection.commit()
    connection.close()


def test_a_store_written_by_a_newer_package_is_refused_with_what_to_do(tmp_path: Path) -> None:
    path = tmp_path / "new.sqlite"
    _make_newer(path)
    with pytest.raises(StoreVersionError, match=r"version 99 was written by a newer softprop-data.*upgrade"):
        LeaderboardStore(path)
    result = CliRunner().invoke(main, ["leaderboard", "show", "--store", str(path)])
    assert result.exit_code == 1 and result.output.count("\n") == 1 and "newer softprop-data" in result.output


def test_a_file_that_is_not_a_store_is_refused(tmp_path: Path) -> None:
    text = tmp_path / "notes.sqlite"
    text.write_text("not a database at all, just some text " * 100)
    with pytest.raises(LeaderboardError, match="not a leaderboard store"):
        LeaderboardStore(text)
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE things (x)").connection.commit()
    with pytest.raises(LeaderboardError, match="not a leaderboard store"):
        LeaderboardStore(other)


def test_showing_a_missing_store_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(LeaderboardError, match="leaderboard submit"):
        LeaderboardStore(tmp_path / "none.sqlite", create=False)
    assert not (tmp_path / "none.sqlite").exists()


def test_the_same_submission_is_stored_once(tmp_path: Path) -> None:
    with LeaderboardStore(tmp_path / "lb.sqlite") as store:
        first = store.add(fake_entry("knn", 5.0))
        again = store.add(fake_entry("knn renamed", 4.0, sha=first.entry.submission_sha256))
        assert not first.duplicate and again.duplicate and again.entry_id == first.entry_id
        assert again.entry.method == "knn"
        assert len(store.entries()) == 1


def test_a_writer_waits_for_a_lock_held_by_another_connection_instead_of_failing(tmp_path: Path) -> None:
    path = tmp_path / "lb.sqlite"
    LeaderboardStore(path).close()
    holder = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")
    release = threading.Timer(1.0, lambda: holder.execute("COMMIT"))
    release.start()
    started = time.monotonic()
    with LeaderboardStore(path, busy_timeout_s=0.1, retry_for_s=30.0) as store:
        store.add(fake_entry("knn", 5.0))
        assert len(store.entries()) == 1
    release.join()
    assert time.monotonic() - started >= 0.9


def test_a_lock_held_past_the_retry_timeout_is_reported_as_busy(tmp_path: Path) -> None:
    path = tmp_path / "lb.sqlite"
    with LeaderboardStore(path, busy_timeout_s=0.05, retry_for_s=0.5) as store:
        holder = sqlite3.connect(path, isolation_level=None)
        holder.execute("BEGIN IMMEDIATE")
        try:
            with pytest.raises(StoreBusyError, match=re.escape("locked for over 0.5 s; try again")):
                store.add(fake_entry("knn", 5.0))
        finally:
            holder.execute("ROLLBACK")
        assert store.entries() == []


def _as_version_2(path: Path) -> None:
    """Turn a new store back into the layout of schema version 2 (before softprop-metrics/1.1), keeping its rows."""
    connection = sqlite3.connect(path)
    names = [row[1] for row in connection.execute("PRAGMA table_info(entries)")]
    kept = [
        name for name in names if name not in ("scoring_fingerprint", "board_floor_json", "reference", "viewer_json")
    ]
    columns = ", ".join(kept)
    connection.executescript(
        f"""
        BEGIN;
        CREATE TABLE old_entries AS SELECT {columns} FROM entries;
        DROP TABLE entries;
        CREATE TABLE entries (
            id INTEGER PRIMARY KEY, {
            ", ".join(f"{name} {'REAL' if name == 'runtime_ms_per_frame' else 'TEXT'}" for name in kept[1:])
        },
            UNIQUE (submission_sha256, dataset_fingerprint, split_sha256));
        INSERT INTO entries ({columns}) SELECT {columns} FROM old_entries;
        DROP TABLE old_entries;
        CREATE INDEX entries_board ON entries (dataset_fingerprint, split_sha256);
        DELETE FROM schema_version WHERE version > 2;
        COMMIT;
        """
    )
    connection.close()


def test_a_store_of_1_0_entries_is_migrated_and_then_takes_the_1_1_entry_of_the_same_submission(
    tmp_path: Path,
) -> None:
    path = tmp_path / "v2.sqlite"
    with LeaderboardStore(path) as store:
        store.add(fake_entry("knn", 5.0))
    _as_version_2(path)
    with LeaderboardStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION == 4
        rescored = store.add(fake_entry("knn", 6.0, version=CURRENT, floor=1.0, board_floor=1.5))
        assert not rescored.duplicate  # the same predictions under 1.1: another board, another entry
        assert store.add(fake_entry("knn", 6.0, version=CURRENT)).duplicate
        entries = [entry for _, entry in store.entries()]
    assert [(entry.metric_version, entry.version) for entry in entries] == [(LEGACY, "1.0.0"), (CURRENT, "1.1.0")]
    assert entries[0] == fake_entry("knn", 5.0) and entries[1].board_floor is not None
    assert entries[1].scoring_fingerprint == "c" * 64


def test_a_read_only_store_of_an_older_version_is_read_as_it_is_and_never_migrated(tmp_path: Path) -> None:
    path = tmp_path / "v2.sqlite"
    with LeaderboardStore(path) as store:
        store.add(fake_entry("knn", 5.0))
    _as_version_2(path)
    before = path.read_bytes()
    with LeaderboardStore(path, read_only=True) as store:
        assert store.schema_version == 2 and [entry.method for _, entry in store.entries()] == ["knn"]
    result = CliRunner().invoke(main, ["leaderboard", "show", "--store", str(path), "--metric", "hd95_mm.mean"])
    assert result.exit_code == 0 and "hd95_mm is not in softprop-metrics/1.0" in result.output, result.output
    assert path.read_bytes() == before
