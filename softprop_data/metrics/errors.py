"""The metrics' one error, a :class:`~softprop_data.errors.SoftPropError` like every other."""

from __future__ import annotations

from softprop_data.errors import SoftPropError

__all__ = ["MetricError"]


class MetricError(SoftPropError):
    """Inputs a metric cannot score: an empty or malformed cloud, an empty aggregate, a bad size."""
