"""Aggregation of per-frame scores: over all frames, per session and over sessions."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from softprop_data.metrics.errors import MetricError

__all__ = ["aggregate", "aggregate_rows", "relative_error"]

_PERCENTILES = {"p90": 90.0, "p95": 95.0, "p99": 99.0}


def aggregate(values: Sequence[float]) -> dict[str, float]:
    """``count``, ``mean``, ``median``, ``max`` and ``p90``/``p95``/``p99`` (numpy, linear) of ``values``."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise MetricError("no values to aggregate")
    summary = {
        "count": float(array.size),
        "mean": float(array.mean()),
        "median": float(np.median(array)),
        "max": float(array.max()),
    }
    summary.update({name: float(np.percentile(array, q, method="linear")) for name, q in _PERCENTILES.items()})
    return summary


def _value(row: Mapping[str, Any], key: str) -> float:
    if key not in row:
        raise MetricError(f"row has no {key!r} column (has {sorted(row)})")
    return float(row[key])


def aggregate_rows(
    rows: Iterable[Mapping[str, Any]], keys: Sequence[str], group_key: str = "session_id"
) -> dict[str, dict[str, Any]]:
    """Per metric in ``keys``: ``overall`` (all frames), ``per_group`` (by ``group_key``) and
    ``mean_over_sessions`` (the unweighted mean of the groups' means, so long and short
    sessions count alike). Groups keep the order they first appear in.
    """
    columns: dict[str, list[float]] = {key: [] for key in keys}
    groups: dict[Any, dict[str, list[float]]] = {}
    for row in rows:
        group = groups.setdefault(row[group_key] if group_key in row else _missing(group_key), {k: [] for k in keys})
        for key in keys:
            value = _value(row, key)
            columns[key].append(value)
            group[key].append(value)
    result: dict[str, dict[str, Any]] = {}
    for key in keys:
        per_group = {name: aggregate(values[key]) for name, values in groups.items()}
        result[key] = {
            "overall": aggregate(columns[key]),
            "per_group": per_group,
            "mean_over_sessions": float(np.mean([summary["mean"] for summary in per_group.values()])),
        }
    return result


def _missing(key: str) -> Any:
    raise MetricError(f"row has no {key!r} column to group by")


def relative_error(mean_hausdorff_mm: float, body_size_mm: float) -> float:
    """``mean_hausdorff_mm / body_size_mm``, a fraction (DeepSoRo: 0.003 of the 400 mm toy's height)."""
    if not body_size_mm > 0.0:
        raise MetricError(f"body size must be positive, got {body_size_mm} mm")
    return float(mean_hausdorff_mm) / float(body_size_mm)
