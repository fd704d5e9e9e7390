"""The leaderboard: a SQLite store of re-scored submissions, ranked boards, and the published pages.

``submit`` scores predictions again (``softprop_data.scoring.score``) and stores the row;
``LeaderboardStore`` is the store and ``stored_entries`` (``read_store``) reads it whole, read-only;
``boards`` ranks, one board per dataset, split, part and metric version (``versions``: 1.0 entries
keep their version and never share a board with 1.1 ones; a board with truth shows its floor row);
``submit`` also stores each entry's viewer frames (``frames``, ``viewer_data``) and, with
``reference``, marks a reference row (``marks.mark_reference`` marks one already stored);
``write_board`` renders README.md, index.html (``page``: the boards in their groups, ``groups``, with
a Canvas 2D viewer per entry, ``viewers``), entries/*.json and viewers/*.js into a folder it owns
only those files of (``published``); ``import_entries`` rebuilds a store from those entries;
``export_public`` writes a dataset without its test clouds and the hidden labels apart.
"""

from __future__ import annotations

from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.errors import EntryError, LeaderboardError, StoreBusyError, StoreVersionError
from softprop_data.leaderboard.public import export_public
from softprop_data.leaderboard.ranking import DEFAULT_METRIC, boards
from softprop_data.leaderboard.render import write_board
from softprop_data.leaderboard.store import DEFAULT_STORE, LeaderboardStore, read_store, stored_entries
from softprop_data.leaderboard.submit import import_entries, submit

__all__ = [
    "DEFAULT_METRIC",
    "DEFAULT_STORE",
    "Entry",
    "EntryError",
    "LeaderboardError",
    "LeaderboardStore",
    "StoreBusyError",
    "StoreVersionError",
    "boards",
    "export_public",
    "import_entries",
    "read_store",
    "stored_entries",
    "submit",
    "write_board",
]
