"""Boards and ranks: entries of one dataset and split, ordered by one metric with a fixed tie rule.

A board is every entry of one dataset fingerprint and one split sha256. Entries are ranked by the
chosen metric (``hausdorff_mm.mean`` unless told): lower first, except F-score, precision and
recall, where higher is better. Values equal to 1e-6 (a nanometre in mm) tie; ties go to the lower
mean Chamfer distance, then to the earlier submission (``submitted_utc``), then to the smaller
submission sha256, so the order never depends on the store. Entries without the metric come last.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from softprop_data.leaderboard.entries import Entry
from softprop_data.leaderboard.errors import LeaderboardError

__all__ = ["DEFAULT_METRIC", "Board", "Ranked", "boards", "higher_is_better", "metric_value", "rank"]

DEFAULT_METRIC = "hausdorff_mm.mean"
TIE_METRIC = "chamfer_mm.mean"
_HIGHER_IS_BETTER = ("fscore@", "precision@", "recall@")
_DECIMALS = 6


@dataclass(frozen=True)
class Ranked:
    rank: int
    entry: Entry
    value: float | None


@dataclass(frozen=True)
class Board:
    """Every entry of one dataset and split, ranked."""

    dataset_name: str
    dataset_fingerprint: str
    split_name: str
    split_sha256: str
    metric: str
    ranked: list[Ranked]

    @property
    def title(self) -> str:
        return f"{self.dataset_name} / {self.split_name}"

    @property
    def key(self) -> str:
        """A short id that tells apart boards with the same names: fingerprint and split sha prefixes."""
        return f"{self.dataset_fingerprint[:8]}-{self.split_sha256[:8]}"

    def to_dicts(self) -> list[dict[str, Any]]:
        """The ranked entries as JSON objects, best first, with their scores (``leaderboard show --json``)."""
        return [self._shown(ranked) for ranked in self.ranked]

    def _shown(self, ranked: Ranked) -> dict[str, Any]:
        entry = ranked.entry
        scores = {key: value for key, value in entry.results.items() if isinstance(value, dict) and "mean" in value}
        return {
            "rank": ranked.rank,
            "method": entry.method,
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
            "package_version": entry.package_version,
            "submission_sha256": entry.submission_sha256,
            "submitted_utc": entry.submitted_utc,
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


def rank(entries: Iterable[Entry], metric: str = DEFAULT_METRIC) -> list[Ranked]:
    """Best first, by the module's rule; ranks are 1, 2, 3... with no shared places."""
    scored = [(entry, metric_value(entry.results, metric)) for entry in entries]
    scored.sort(key=lambda pair: _sort_key(pair[0], pair[1], metric))
    return [Ranked(place, entry, value) for place, (entry, value) in enumerate(scored, start=1)]


def _matches(entry: Entry, dataset: str | None, split: str | None) -> bool:
    dataset_ok = dataset is None or dataset == entry.dataset_name or entry.dataset_fingerprint.startswith(dataset)
    split_ok = split is None or split == entry.split_name or entry.split_sha256.startswith(split)
    return dataset_ok and split_ok


def boards(
    entries: Iterable[Entry], metric: str = DEFAULT_METRIC, *, dataset: str | None = None, split: str | None = None
) -> list[Board]:
    """One ranked board per dataset fingerprint and split sha256, sorted by dataset then split name.

    ``dataset`` keeps entries whose dataset name equals it or whose fingerprint starts with it;
    ``split`` likewise with the split name or sha256.
    """
    chosen = [entry for entry in entries if _matches(entry, dataset, split)]
    if chosen and all(metric_value(entry.results, metric) is None for entry in chosen):
        names = sorted(
            key for key, value in chosen[0].results.items() if isinstance(value, Mapping) and "mean" in value
        )
        raise LeaderboardError(
            f"metric {metric!r} is in no entry; give NAME.STATISTIC, e.g. {DEFAULT_METRIC}, with NAME one of "
            f"{', '.join(names)} and STATISTIC mean, median, max, p90, p95 or p99"
        )
    grouped: dict[tuple[str, str], list[Entry]] = {}
    for entry in chosen:
        grouped.setdefault((entry.dataset_fingerprint, entry.split_sha256), []).append(entry)
    made = [
        Board(
            members[0].dataset_name,
            fingerprint,
            members[0].split_name,
            split_sha,
            metric,
            rank(members, metric),
        )
        for (fingerprint, split_sha), members in grouped.items()
    ]
    return sorted(made, key=lambda board: (board.dataset_name, board.split_name, board.key))
