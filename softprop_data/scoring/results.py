"""The content of ``results.json``: every aggregate of a scored submission, and what it was scored against.

``ScoreResults.to_dict`` writes protocol 1.1 (``softprop-metrics/1.1``); ``ScoreResults.from_dict`` reads
1.1 and 1.0 files (labelled by ``metric_version``; a 1.0 file has ``legacy_deepsoro`` in mm², no floor and
no scoring fingerprint), and with ``require="1.1"`` refuses a 1.0 file with one line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from softprop_data.metrics import (
    DEPTH_TOLERANCE,
    METRIC_VERSION,
    METRIC_VERSION_1_0,
    RADIUS_FACTOR,
    aggregate_rows,
)
from softprop_data.scoring.errors import ResultsError
from softprop_data.scoring.rows import VISIBLE, FrameRow

__all__ = [
    "LEGACY_NOTE",
    "LEGACY_NOTE_1_0",
    "NO_FLOOR_NOTE",
    "FloorSummary",
    "MetricSummary",
    "ScoreConfig",
    "ScoreResults",
    "Statistics",
    "summarise_floor",
    "summarise_rows",
    "visibility_parameters",
]

LEGACY_NOTE = (
    "legacy_deepsoro_m2 is the official DeepSoRo script's number in its own units: max over the predicted points "
    "of the squared distance to the ground truth, from metre inputs, in m^2; never compare it with hausdorff_mm"
)
LEGACY_NOTE_1_0 = (
    "legacy_deepsoro is the official DeepSoRo script's number (max squared pred-to-gt distance); "
    "never compare it with hausdorff_mm"
)
FLOOR_NOTE = (
    "the floor is the noiseless truth surface sampled by area (seed from the frame uid) at the submission's points "
    "per frame and view, kept where the view sees it, scored like a submission: the best score the sensor's noise "
    "allows"
)
NO_FLOOR_NOTE = "the dataset carries no noiseless truth: no floor"

Statistics = dict[str, float]
"""``count``, ``mean``, ``median``, ``max``, ``p90``, ``p95`` and ``p99`` of one metric."""


def visibility_parameters() -> dict[str, Any]:
    return {"radius_factor": RADIUS_FACTOR, "depth_tolerance": DEPTH_TOLERANCE}


@dataclass(frozen=True)
class MetricSummary:
    """One metric over every scored (frame, view), per session, and the mean of the sessions' means."""

    overall: Statistics
    by_session: dict[str, Statistics]
    mean_over_sessions: float


@dataclass(frozen=True)
class FloorSummary:
    """The oracle's scores under the same column names (``results.json`` ``floor``)."""

    metrics: dict[str, MetricSummary]
    points: str | int  # "as submitted", or the fixed count of a board's floor row
    seconds: float  # the floor's share of the scoring time (thread time spent on it, over the workers)

    def to_dict(self) -> dict[str, Any]:
        return {
            "points": self.points,
            "metrics": {key: summary.overall for key, summary in self.metrics.items()},
            "by_session": {key: summary.by_session for key, summary in self.metrics.items()},
            "mean_over_sessions": {key: summary.mean_over_sessions for key, summary in self.metrics.items()},
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FloorSummary:
        metrics = {
            key: MetricSummary(dict(stats), dict(data["by_session"][key]), float(data["mean_over_sessions"][key]))
            for key, stats in data["metrics"].items()
        }
        return cls(metrics, data["points"], float(data["seconds"]))


@dataclass(frozen=True)
class ScoreConfig:
    part: str
    taus_mm: tuple[float, ...]
    workers: int
    scheduler: str


@dataclass(frozen=True)
class ScoreResults:
    """What ``score`` computed; ``to_dict`` is ``results.json``."""

    metrics: dict[str, MetricSummary]  # by column: plain metrics, legacy, then the visible_ ones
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
    floor: FloorSummary | None = None
    floor_note: str = NO_FLOOR_NOTE
    scoring_fingerprint: str | None = None  # None only in 1.0 results
    visibility: dict[str, Any] = field(default_factory=visibility_parameters)

    @property
    def is_legacy_version(self) -> bool:
        """True for results scored under ``softprop-metrics/1.0``."""
        return self.metric_version == METRIC_VERSION_1_0

    @property
    def version_label(self) -> str:
        """``1.1``, or ``1.0 (legacy protocol)``: how to show the version beside the numbers."""
        return "1.0 (legacy protocol)" if self.is_legacy_version else self.metric_version.rsplit("/", 1)[-1]

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            **{key: summary.overall for key, summary in self.metrics.items()},
            "relative_error": self.relative_error,
            "by_session": {key: summary.by_session for key, summary in self.metrics.items()},
            "mean_over_sessions": {key: summary.mean_over_sessions for key, summary in self.metrics.items()},
            "legacy_note": LEGACY_NOTE_1_0 if self.is_legacy_version else LEGACY_NOTE,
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
        if not self.is_legacy_version:
            data["floor"] = None if self.floor is None else self.floor.to_dict()
            data["floor_note"] = self.floor_note
            data["scoring_fingerprint"] = self.scoring_fingerprint
            data["visibility"] = dict(self.visibility)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, require: str | None = None, where: str = "results") -> ScoreResults:
        """Read a ``results.json`` object, 1.1 or 1.0; ``require="1.1"`` refuses any other version."""
        version = data.get("metric_version") if isinstance(data, Mapping) else None
        if version not in (METRIC_VERSION, METRIC_VERSION_1_0):
            raise ResultsError(f"{where}: metric_version {version!r} is not one softprop-data reads; score it again")
        if require is not None and version != f"softprop-metrics/{require}":
            raise ResultsError(
                f"{where}: scored under {version}, but softprop-metrics/{require} is needed; "
                "score the submission again with this softprop-data"
            )
        try:
            by_session, means = data["by_session"], data["mean_over_sessions"]
            metrics = {
                key: MetricSummary(dict(data[key]), dict(by_session[key]), float(means[key])) for key in by_session
            }
            config = data["config"]
            floor = data.get("floor")
            return cls(
                metrics=metrics,
                relative_error=float(data["relative_error"]),
                metric_version=str(version),
                package_version=str(data["package_version"]),
                config=ScoreConfig(
                    str(config["part"]), tuple(config["taus_mm"]), int(config["workers"]), str(config["scheduler"])
                ),
                dataset_fingerprint=str(data["dataset_fingerprint"]),
                split_sha256=str(data["split_sha256"]),
                submission_sha256=str(data["submission_sha256"]),
                method=str(data["method"]),
                runtime_ms_per_frame=data["runtime_ms_per_frame"],
                hardware=str(data["hardware"]),
                frames=int(data["frames"]),
                scored_frame_views=int(data["scored_frame_views"]),
                plots=tuple(data.get("plots", ())),
                floor=None if floor is None else FloorSummary.from_dict(floor),
                floor_note=str(data.get("floor_note", NO_FLOOR_NOTE)),
                scoring_fingerprint=data.get("scoring_fingerprint"),
                visibility=dict(data.get("visibility") or visibility_parameters()),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            problem = f"not a complete {version} results object ({error!r})"
            raise ResultsError(f"{where}: {problem}; score it again") from None


def summarise_rows(rows: Sequence[FrameRow]) -> dict[str, MetricSummary]:
    """Each metric's aggregates: the plain ones over every row, the ``visible_`` ones over rows with a mask."""
    keys = list(rows[0].scores)
    summaries = _summaries([row.columns() for row in rows], keys)
    visible_rows = [row for row in rows if row.visible is not None]
    if visible_rows:
        first = visible_rows[0].visible or {}
        summaries.update(_summaries([row.columns() for row in visible_rows], [f"{VISIBLE}{key}" for key in first]))
    return summaries


def summarise_floor(rows: Sequence[FrameRow], points: str | int, seconds: float) -> FloorSummary | None:
    """The floor's aggregates, per column over the rows whose oracle has it; None when no row has a floor."""
    floors = [(row.session_id, row.floor) for row in rows if row.floor is not None]
    if not floors:
        return None
    keys = list(dict.fromkeys(key for _, floor in floors for key in floor))
    metrics: dict[str, MetricSummary] = {}
    for key in keys:
        columns: list[dict[str, str | float]] = [
            {"session_id": session, key: floor[key]} for session, floor in floors if key in floor
        ]
        metrics.update(_summaries(columns, [key]))
    return FloorSummary(metrics, points, seconds)


def _summaries(columns: Sequence[Mapping[str, str | float]], keys: list[str]) -> dict[str, MetricSummary]:
    found = aggregate_rows(columns, keys)
    return {
        key: MetricSummary(found[key]["overall"], found[key]["per_group"], found[key]["mean_over_sessions"])
        for key in keys
    }
