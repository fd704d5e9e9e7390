"""Command modules of the ``softprop-data`` CLI, one per concern, each thin over the library.

Each module defines click commands (or groups) and lists them in its ``COMMANDS``; ``cli.main``
adds them all. Library imports stay inside the command functions so that ``--help`` is fast.
"""

from __future__ import annotations

import click

from softprop_data.commands import (
    ablation,
    convert,
    dataset,
    dataset_tools,
    leaderboard,
    models,
    scoring,
    simulate,
    splits,
)

__all__ = ["COMMANDS"]

COMMANDS: list[click.Command] = [
    *models.COMMANDS,
    *ablation.COMMANDS,
    *leaderboard.COMMANDS,
    *dataset.COMMANDS,
    *dataset_tools.COMMANDS,
    *simulate.COMMANDS,
    *splits.COMMANDS,
    *scoring.COMMANDS,
    *convert.COMMANDS,
]
