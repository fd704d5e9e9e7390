"""The error of the baselines package."""

from __future__ import annotations

from softprop_data.errors import SoftPropError

__all__ = ["BaselineError"]


class BaselineError(SoftPropError):
    """A baseline cannot be fitted or applied."""
