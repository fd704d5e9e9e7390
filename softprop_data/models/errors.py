"""Errors of the reference models: training, checkpoints and prediction."""

from __future__ import annotations

from softprop_data.errors import SoftPropError, UsageError

__all__ = ["CheckpointError", "ModelError", "OptionError"]


class ModelError(SoftPropError):
    """A model cannot be built, trained or applied as asked."""


class CheckpointError(ModelError):
    """A checkpoint or run folder is missing, corrupt, foreign or unsafe."""


class OptionError(ModelError, UsageError):
    """A training or prediction option outside its documented range (bad usage: the CLI exits 2)."""
