"""Metric versions on the leaderboard: which entry format goes with which, labels, and the 1.1-only refusal.

A board is one (dataset, split, part, metric version): a ``softprop-metrics/1.0`` entry and a
``softprop-metrics/1.1`` one never share a board or a ranking. Entries of ``softprop-metrics/1.0``
are written in entry format 1.0.0 (``schemas/leaderboard-entry-1.0.json``), as they were published;
every later metric version in entry format 1.1.0 (``schemas/leaderboard-entry-1.1.json``), which adds
the ``scoring_fingerprint`` and the board's ``board_floor`` row, or, where the entry is a reference row
or carries its viewer frames, in 1.2.0 (``-1.2.json``: adds ``reference`` and ``viewer``), so that an
entry without either re-renders byte for byte as it was published.
"""

from __future__ import annotations

import re

__all__ = [
    "ENTRY_VERSIONS",
    "FLOOR_LABEL",
    "FLOOR_POINTS",
    "LEGACY_LABEL",
    "LEGACY_METRIC_VERSION",
    "NO_FLOOR_ROW",
    "NO_TRUTH",
    "RESCORE",
    "entry_version",
    "is_legacy",
    "is_metric_name",
    "version_order",
]

LEGACY_METRIC_VERSION = "softprop-metrics/1.0"
LEGACY_LABEL = "softprop-metrics/1.0: legacy_deepsoro in mm², no floor, occlusion filter without depth test"
FLOOR_LABEL = "floor (oracle, not ranked)"
FLOOR_POINTS = 10_000
"""A board's floor row: the oracle (the noiseless truth surface, sampled by area) at this many points."""
NO_TRUTH = "no floor: the dataset carries no noiseless truth"
NO_FLOOR_ROW = "no floor row stored for this board; submit an entry again to compute it"
RESCORE = "re-score it with this softprop-data (softprop-data score ..., then leaderboard submit)"

ENTRY_VERSIONS = {
    "1.0.0": "leaderboard-entry-1.0.json",
    "1.1.0": "leaderboard-entry-1.1.json",
    "1.2.0": "leaderboard-entry-1.2.json",
}
"""Each entry format version this package reads and the schema (in ``schemas/``) it is checked against."""

_VERSION = re.compile(r"^softprop-metrics/([0-9]+)\.([0-9]+)$")
_METRIC_NAME = re.compile(
    r"^(visible_)?(hausdorff[a-z_]*_mm|chamfer[a-z_]*_mm2?|(fscore|precision|recall)@[0-9.]+mm|"
    r"legacy_deepsoro[a-z0-9_]*|hd95_mm)\.(count|mean|median|max|min|p90|p95|p99)$"
)
"""A per-frame metric of some metric version (the entry schemas' ``metric_name``) and a statistic."""


def is_legacy(metric_version: str) -> bool:
    return metric_version == LEGACY_METRIC_VERSION


def entry_version(metric_version: str, extended: bool = False) -> str:
    """The entry format an entry of ``metric_version`` is written in: 1.0.0 for 1.0 results, else 1.1.0.

    ``extended``: the entry is a reference row or carries viewer frames, which 1.2.0 adds (never on 1.0).
    """
    if is_legacy(metric_version):
        return "1.0.0"
    return "1.2.0" if extended else "1.1.0"


def version_order(metric_version: str) -> tuple[int, int]:
    """(major, minor) of ``softprop-metrics/M.N``, for sorting boards newest first; (0, 0) if unparsable."""
    found = _VERSION.match(metric_version)
    return (int(found.group(1)), int(found.group(2))) if found else (0, 0)


def is_metric_name(metric: str) -> bool:
    """Whether ``NAME.STATISTIC`` names a metric of some version, e.g. ``hd95_mm.mean`` (1.1 only)."""
    return _METRIC_NAME.match(metric) is not None
