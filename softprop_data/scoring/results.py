"""The content of ``results.json``: every aggregate of a scored submission, and what it was scored against."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from softprop_data.metrics import aggregate_rows
from softprop_data.scoring.rows import VISIBLE, FrameRow

__all__ = ["LEGACY_NOTE", "MetricSummary", "ScoreConfig", "ScoreResults", "Statistics", "summarise_rows"]

LEGACY_NOTE = (
    "legacy_deepsoro is the official DeepSoRo script's number (max squared pred-to-gt distance); "
    "never compare it with hausdorff_mm"
)

Statistics = dict[str, float]
"""``count``, ``mean``, ``median``, ``max``, ``p90``, ``p95`` and ``p99`` of one metric."""


@dataclass(frozen=True)
class MetricSummary:
    """One metric over every scored (frame, view), per session, and the mean of the sessions' means."""

    overall: Statistics
    by_session: dict[str, Statistics]
    mean_over_sessions: float


@dataclass(frozen=True)
class ScoreConfig:
    part: str
    taus_mm: tuple[float, ...]
    workers: int
    scheduler: str


@dataclass(frozen=True)
class ScoreResults:
    """What ``score`` computed; ``to_dict`` is ``results.json``."""

    metrics: dict[str, MetricSummary]  # by column: plain metrics, legacy_deepsoro, then the visible_ ones
    relative_error: float  # mean Hausdorff / body size
    metric_version: str
    package_version: str
    config: ScoreConfig
    dataset_fingerprint: str
    split_sha256: str
    submission_sha256: str
    method: str
    runtime_ms_per_frame: float | None
    hardware: str
    frames: int
    scored_frame_views: int
    plots: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {
            **{key: summary.overall for key, summary in self.metrics.items()},
            "relative_error": self.relative_error,
            "by_session": {key: summary.by_session for key, summary in self.metrics.items()},
            "mean_over_sessions": {key: summary.mean_over_sessions for key, summary in self.metrics.items()},
            "legacy_note": LEGACY_NOTE,
            "metric_version": self.metric_version,
            "package_version": self.package_version,
            "config": {
                "part": self.config.part,
                "taus_mm": list(self.config.taus_mm),
                "workers": self.config.workers,
                "scheduler": self.config.scheduler,
            },
            "dataset_fingerprint": self.dataset_fingerprint,
            "split_sha256": self.split_sha256,
            "submission_sha256": self.submission_sha256,
            "method": self.method,
            "runtime_ms_per_frame": self.runtime_ms_per_frame,
            "hardware": self.hardware,
            "frames": self.frames,
            "scored_frame_views": self.scored_frame_views,
            "plots": list(self.plots),
        }


def summarise_rows(rows: Sequence[FrameRow]) -> dict[str, MetricSummary]:
    """Each metric's aggregates: the plain ones over every row, the ``visible_`` ones over rows with a mask."""
    keys = list(rows[0].scores)
    summaries = _summaries([row.columns() for row in rows], keys)
    visible_rows = [row for row in rows if row.visible is not None]
    if visible_rows:
        first = visible_rows[0].visible or {}
        summaries.update(_summaries([row.columns() for row in visible_rows], [f"{VISIBLE}{key}" for key in first]))
    return summaries


def _summaries(columns: list[dict[str, str | float]], keys: list[str]) -> dict[str, MetricSummary]:
    found = aggregate_rows(columns, keys)
    return {
        key: MetricSummary(found[key]["overall"], found[key]["per_group"], found[key]["mean_over_sessions"])
        for key in keys
    }
