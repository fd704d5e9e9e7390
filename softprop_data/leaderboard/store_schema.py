"""The store's tables: the migrations that build them, one schema version each, and the columns read back.

Version 1 creates ``entries``; 2 adds the ``entries_board`` index; 3 (softprop-metrics/1.1) rebuilds
``entries`` with ``scoring_fingerprint`` and ``board_floor_json`` (the board's floor row, format 1.1
entries) and widens the unique key to the board: (submission sha256, dataset fingerprint, split
sha256, part, metric version), so the same predictions scored under 1.0 and 1.1 are two entries on
two boards. The rebuild copies every row with its id; 1.0 rows get NULL in the new columns.
A store older than version 3 opened read-only is read as it is, with NULL for those columns.
Version 4 adds ``reference`` (0 or 1: a reference row, ``leaderboard submit --reference`` or ``mark-reference``) and
``viewer_json`` (the entry's viewer frames, ``viewer_data``; NULL for entries submitted before it):
entry format 1.2. A store before version 4 read read-only gives 0 and NULL for them.
"""

from __future__ import annotations

from softprop_data.leaderboard.entries import TEXT_FIELDS

__all__ = [
    "COLUMNS",
    "FLOOR_COLUMNS",
    "FLOOR_SCHEMA_VERSION",
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "VIEWER_COLUMNS",
    "VIEWER_DEFAULTS",
    "VIEWER_SCHEMA_VERSION",
]

_ENTRY_COLUMNS_V1 = """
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
    scored_utc TEXT NOT NULL"""
_V1_NAMES = (
    "id, method, authors, description, submission_sha256, dataset_name, dataset_fingerprint, split_name, "
    "split_sha256, part, metric_version, package_version, results_json, per_session_json, runtime_ms_per_frame, "
    "hardware, submitted_utc, scored_utc"
)

MIGRATIONS: tuple[tuple[int, str, tuple[str, ...]], ...] = (
    (
        1,
        "entries: one row per scored submission",
        (
            f"""CREATE TABLE entries (
                id INTEGER PRIMARY KEY,{_ENTRY_COLUMNS_V1},
                UNIQUE (submission_sha256, dataset_fingerprint, split_sha256)
            )""",
        ),
    ),
    (
        2,
        "entries_board: an index for one dataset and split's board",
        ("CREATE INDEX entries_board ON entries (dataset_fingerprint, split_sha256)",),
    ),
    (
        3,
        "entries: scoring_fingerprint, board_floor_json; unique per submission, dataset, split, part, metric version",
        (
            f"""CREATE TABLE entries_v3 (
                id INTEGER PRIMARY KEY,{_ENTRY_COLUMNS_V1},
                scoring_fingerprint TEXT,
                board_floor_json TEXT,
                UNIQUE (submission_sha256, dataset_fingerprint, split_sha256, part, metric_version)
            )""",
            f"INSERT INTO entries_v3 ({_V1_NAMES}) SELECT {_V1_NAMES} FROM entries",
            "DROP TABLE entries",
            "ALTER TABLE entries_v3 RENAME TO entries",
            "CREATE INDEX entries_board ON entries (dataset_fingerprint, split_sha256, part, metric_version)",
        ),
    ),
    (
        4,
        "entries: reference (a reference row) and viewer_json (the frames behind the numbers): entry format 1.2",
        (
            "ALTER TABLE entries ADD COLUMN reference INTEGER NOT NULL DEFAULT 0",
            "ALTER TABLE entries ADD COLUMN viewer_json TEXT",
        ),
    ),
)
SCHEMA_VERSION = MIGRATIONS[-1][0]
FLOOR_SCHEMA_VERSION = 3
"""The first version with ``scoring_fingerprint`` and ``board_floor_json``."""
COLUMNS = (*TEXT_FIELDS, "runtime_ms_per_frame")
FLOOR_COLUMNS = ("scoring_fingerprint", "board_floor_json")
VIEWER_SCHEMA_VERSION = 4
"""The first version with ``reference`` and ``viewer_json``."""
VIEWER_COLUMNS = ("reference", "viewer_json")
VIEWER_DEFAULTS = ("0", "NULL")
"""What a store before version 4 reads for them."""
