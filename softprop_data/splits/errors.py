"""The error of the splits package."""

from __future__ import annotations

from softprop_data.errors import SoftPropError

__all__ = ["SplitError"]


class SplitError(SoftPropError):
    """A split cannot be made, or a manifest does not fit its dataset."""
