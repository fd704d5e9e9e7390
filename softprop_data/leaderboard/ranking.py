"""Boards and ranks: entries of one dataset, split, part and metric version, ordered by one metric.

A board is every entry of one dataset fingerprint, one split sha256, one part and one metric
version: a ``softprop-metrics/1.0`` entry and a ``1.1`` one never share a board or a ranking.
Entries are ranked by the chosen metric, or unless told by their version's (``default_metric``):
``visible_hausdorff_mm.mean`` from 1.1 on, which rates per-view sheets and whole bodies alike (the
plain ``hausdorff_mm.mean`` charges a whole body for the side no view sees), and the plain metric,
the paper's, on 1.0 boards. Lower first, except F-score, precision and recall, where higher is
better. Values equal to 1e-6 (a nanometre in mm) tie; ties go to the lower mean Chamfer distance,
then to the earlier submission (``submitted_utc``), then to the smaller submission sha256, so the
order never depends on the store. Entries without the metric come last; a board none of whose
entries has it (``hd95_mm`` on a 1.0 board) is not ranked and says the metric is not in its version.

A board of a dataset with noiseless truth carries a floor row: the oracle at 10,000 points that
``submit`` computed once for the board and stored with its entries (``Entry.board_floor``; the
earliest-scored entry's row is the board's). It is shown beside the entries, never ranked.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from softprop_data.leaderboard.entries import Entry, entry_file_name
from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.leaderboard.versions import (
    FLOOR_LABEL,
    LEGACY_LABEL,
    NO_FLOOR_ROW,
    NO_TRUTH,
    is_legacy,
    is_metric_name,
    version_order,
)

__all__ = [
    "DEFAULT_METRIC",
    "LEGACY_DEFAULT_METRIC",
    "Board",
    "Ranked",
    "board_floor",
    "boards",
    "default_metric",
    "higher_is_better",
    "metric_value",
    "rank",
]

DEFAULT_METRIC = "visible_hausdorff_mm.mean"
"""What boards of softprop-metrics/1.1 and later rank by unless told."""
LEGACY_DEFAULT_METRIC = "hausdorff_mm.mean"
"""What softprop-metrics/1.0 boards rank by unless told: they were published so."""
TIE_METRIC = "chamfer_mm.mean"
_HIGHER_IS_BETTER = ("fscore@", "precision@", "recall@")
_DECIMALS = 6


@dataclass(frozen=True)
class Ranked:
    rank: int | None  # None on a board that cannot be ranked by the metric
    entry: Entry
    value: float | None


@dataclass(frozen=True)
class Board:
    """Every entry of one dataset, split, part and metric version, ranked; ``floor`` is its reference row."""

    dataset_name: str
    dataset_fingerprint: str
    split_name: str
    split_sha256: str
    metric: str
    ranked: list[Ranked]
    part: str = "test"
    metric_version: str = "softprop-metrics/1.0"
    floor: Mapping[str, Any] | None = None  # the oracle's scores at 10,000 points (results.json's floor shape)
    has_truth: bool = False

    @property
    def title(self) -> str:
        part = "" if self.part == "test" else f" ({self.part})"
        return f"{self.dataset_name} / {self.split_name}{part} · {self.metric_version}"

    @property
    def key(self) -> str:
        """A short id that tells apart boards with the same names: fingerprint and split sha prefixes, version."""
        return f"{self.dataset_fingerprint[:8]}-{self.split_sha256[:8]}-{self.part}-{self.metric_version}"

    @property
    def legacy(self) -> bool:
        return is_legacy(self.metric_version)

    @property
    def version_label(self) -> str | None:
        """What a 1.0 board's numbers mean (``versions.LEGACY_LABEL``); None for later versions."""
        return LEGACY_LABEL if self.legacy else None

    @property
    def ranks_by_metric(self) -> bool:
        """Whether any entry has the metric; a board where none has it is not ranked (see ``metric_note``)."""
        return any(ranked.value is not None for ranked in self.ranked)

    @property
    def metric_note(self) -> str | None:
        """Why the board is not ranked by the metric, or None."""
        if self.ranks_by_metric:
            return None
        name = self.metric.split(".")[0]
        return f"{name} is not in {self.metric_version}: this board is not ranked by {self.metric}"

    @property
    def floor_note(self) -> str | None:
        """Why the board has no floor row, or None where it has one; a 1.0 board says so in its label."""
        if self.floor is not None or self.legacy:
            return None
        return NO_FLOOR_ROW if self.has_truth else NO_TRUTH

    def floor_value(self, metric: str | None = None) -> float | None:
        """The floor row's value of ``metric`` (the board's unless told), None without a floor or that metric."""
        return None if self.floor is None else metric_value(self.floor.get("metrics", {}), metric or self.metric)

    @property
    def scoring_fingerprints(self) -> list[str]:
        """The distinct scoring fingerprints of the board's entries (one where all read the same data)."""
        return sorted({r.entry.scoring_fingerprint for r in self.ranked if r.entry.scoring_fingerprint})

    def to_dicts(self) -> list[dict[str, Any]]:
        """The ranked entries as JSON objects, best first, with their scores (``leaderboard show --json``).

        The floor row is never one of them: each entry names its board's ``floor`` value instead.
        """
        return [self._shown(ranked) for ranked in self.ranked]

    def _floor_shown(self) -> dict[str, Any] | None:
        if self.floor is None:
            return None
        return {"label": FLOOR_LABEL, "points": self.floor.get("points"), "value": self.floor_value()}

    def _shown(self, ranked: Ranked) -> dict[str, Any]:
        entry = ranked.entry
        scores = {key: value for key, value in entry.results.items() if isinstance(value, dict) and "mean" in value}
        return {
            "rank": ranked.rank,
            "method": entry.method,
            "reference": entry.reference,
            "authors": entry.authors,
            "dataset": entry.dataset_name,
            "dataset_fingerprint": entry.dataset_fingerprint,
            "split": entry.split_name,
            "split_sha256": entry.split_sha256,
            "metric": self.metric,
            "value": ranked.value,
            "scores": {**scores, "relative_error": entry.results.get("relative_error")},
            "runtime_ms_per_frame": entry.runtime_ms_per_frame,
            "metric_version": entry.metric_version,
            "version_label": self.version_label,
            "part": entry.part,
            "metric_note": self.metric_note,
            "floor": self._floor_shown(),
            "floor_note": self.floor_note,
            "scoring_fingerprint": entry.scoring_fingerprint,
            "package_version": entry.package_version,
            "submission_sha256": entry.submission_sha256,
            "submitted_utc": entry.submitted_utc,
            "entry_file": entry_file_name(entry),
        }


def higher_is_better(metric: str) -> bool:
    return metric.removeprefix("visible_").startswith(_HIGHER_IS_BETTER)


def _lookup(node: Any, parts: Sequence[str]) -> Any:
    """Walk dotted ``parts`` through nested dicts; keys may hold dots themselves (``fscore@2.5mm``)."""
    if not parts:
        return node
    if not isinstance(node, Mapping):
        return None
    for cut in range(len(parts), 0, -1):
        key = ".".join(parts[:cut])
        if key in node:
            found = _lookup(node[key], parts[cut:])
            if found is not None:
                return found
    return None


def metric_value(results: Mapping[str, Any], metric: str) -> float | None:
    """``results[name][statistic]`` for ``name.statistic`` (or a top-level number like ``relative_error``)."""
    value = _lookup(results, metric.split("."))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _sort_key(entry: Entry, value: float | None, metric: str) -> tuple[Any, ...]:
    sign = -1.0 if higher_is_better(metric) else 1.0
    primary = math.inf if value is None else sign * round(value, _DECIMALS)
    tie = metric_value(entry.results, TIE_METRIC)
    return (value is None, primary, math.inf if tie is None else tie, entry.submitted_utc, entry.submission_sha256)


def default_metric(metric_version: str) -> str:
    """The metric a board of ``metric_version`` ranks by unless told: plain on 1.0, visible from 1.1 on."""
    return LEGACY_DEFAULT_METRIC if is_legacy(metric_version) else DEFAULT_METRIC


def rank(entries: Iterable[Entry], metric: str | None = None) -> list[Ranked]:
    """Best first, by the module's rule; ranks are 1, 2, 3... with no shared places.

    ``metric`` None: the entries' version's (``default_metric``; one board's entries share a version).
    Where no entry has the metric, none is ranked (rank None), in the tie rule's order.
    """
    entries = list(entries)
    if metric is None:
        metric = default_metric(entries[0].metric_version) if entries else DEFAULT_METRIC
    scored = [(entry, metric_value(entry.results, metric)) for entry in entries]
    scored.sort(key=lambda pair: _sort_key(pair[0], pair[1], metric))
    ranked = any(value is not None for _, value in scored)
    return [Ranked(place if ranked else None, entry, value) for place, (entry, value) in enumerate(scored, start=1)]


def board_floor(entries: Iterable[Entry]) -> Mapping[str, Any] | None:
    """The board's floor row: that of its earliest-scored entry carrying one (the store plays no part)."""
    carrying = [entry for entry in entries if entry.board_floor is not None]
    if not carrying:
        return None
    first = min(carrying, key=lambda entry: (entry.scored_utc, entry.submitted_utc, entry.submission_sha256))
    return first.board_floor


def _has_truth(entries: Sequence[Entry]) -> bool:
    """Whether the board's dataset carries noiseless truth: a floor in some entry's results or a floor row."""
    return any(entry.board_floor is not None or entry.results.get("floor") is not None for entry in entries)


def _matches(entry: Entry, dataset: str | None, split: str | None) -> bool:
    dataset_ok = dataset is None or dataset == entry.dataset_name or entry.dataset_fingerprint.startswith(dataset)
    split_ok = split is None or split == entry.split_name or entry.split_sha256.startswith(split)
    return dataset_ok and split_ok


def boards(
    entries: Iterable[Entry], metric: str | None = None, *, dataset: str | None = None, split: str | None = None
) -> list[Board]:
    """One ranked board per dataset fingerprint, split sha256, part and metric version.

    Each board ranks by ``metric``, or where it is None by its version's (``default_metric``). Boards
    of the newest metric version come first, then by dataset, split and part. ``dataset`` keeps
    entries whose dataset name equals it or whose fingerprint starts with it; ``split``
    likewise with the split name or sha256. A metric that no chosen entry has is refused, unless it
    is a metric of some version (``hd95_mm.mean`` on 1.0 entries): then its boards say it is not in theirs.
    """
    chosen = [entry for entry in entries if _matches(entry, dataset, split)]
    if metric is not None:
        _check_metric(chosen, metric)
    grouped: dict[tuple[str, str, str, str], list[Entry]] = {}
    for entry in chosen:
        grouped.setdefault(entry.board_key, []).append(entry)
    made = [
        _board(members, metric or default_metric(version), version) for (_, _, _, version), members in grouped.items()
    ]
    return sorted(
        made,
        key=lambda board: (
            tuple(-number for number in version_order(board.metric_version)),
            board.dataset_name,
            board.split_name,
            board.part,
            board.key,
        ),
    )


def _board(members: Sequence[Entry], metric: str, version: str) -> Board:
    first = members[0]
    return Board(
        first.dataset_name,
        first.dataset_fingerprint,
        first.split_name,
        first.split_sha256,
        metric,
        rank(members, metric),
        part=first.part,
        metric_version=version,
        floor=None if is_legacy(version) else board_floor(members),
        has_truth=not is_legacy(version) and _has_truth(members),
    )


def _check_metric(chosen: Sequence[Entry], metric: str) -> None:
    """Refuse a metric that no chosen entry has and that is no metric of any version (a typo)."""
    missing = all(metric_value(entry.results, metric) is None for entry in chosen)
    if chosen and missing and not is_metric_name(metric):
        names = sorted(
            key for key, value in chosen[0].results.items() if isinstance(value, Mapping) and "mean" in value
        )
        raise LeaderboardError(
            f"metric {metric!r} is in no entry; give NAME.STATISTIC, e.g. {DEFAULT_METRIC}, with NAME one of "
            f"{', '.join(names)} and STATISTIC mean, median, max, p90, p95 or p99"
        )
