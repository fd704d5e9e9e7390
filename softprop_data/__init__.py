"""softprop-data: soft-robot proprioception datasets and benchmark."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from softprop_data.errors import SoftPropError

try:
    __version__ = version("softprop-data")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["SoftPropError", "__version__"]
