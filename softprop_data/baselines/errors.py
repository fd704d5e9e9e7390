"""The errors of the baselines package."""

from __future__ import annotations

from softprop_data.errors import SoftPropError, UsageError

__all__ = ["BaselineError", "BaselineUsageError"]


class BaselineError(SoftPropError):
    """A baseline cannot be fitted or applied."""


class BaselineUsageError(BaselineError, UsageError):
    """A baseline refuses its inputs before any work (no truth to learn from, no val part to choose on): the CLI
    exits 2."""
