"""The caps on every number a command takes that sizes its work, memory or output (docs/reliability.md, "Caps").

One table, ``CAPS``, for the command line and the library: each option that sizes work (frames,
sessions, folds, steps, seconds), memory (image sides, batch, points, latent, PCA components) or
output, and the workers that run it, has a fixed range. The commands' options check their value
against it before any work (``commands.checked.capped``: a one-line usage error naming the option
and the cap, exit 2); the library checks the same names where it takes them (``SimulationConfig.check``,
``TrainConfig.check``, ``predict``), and ``models.run_checks`` holds ``run.json`` to the same ranges.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

__all__ = ["CAPS", "MAX_LIST", "Range", "cap_problem", "range_problem", "shown"]


class Range(NamedTuple):
    """``[low, high]``; a real-valued range with ``low`` 0 excludes 0 (a rate, a duration)."""

    low: float
    high: float
    integer: bool = True

    @property
    def exclusive(self) -> bool:
        return not self.integer and self.low == 0


CAPS: dict[str, Range] = {
    # simulate
    "frames": Range(1, 1_000_000),  # over all sessions; the largest preset has 7,000
    "sessions": Range(1, 10_000),  # the presets have 4 to 11
    "internal_image_side": Range(8, 2048),  # --image-size: internal images are SIZE x SIZE
    "depth_side": Range(16, 2048),  # each of --depth-size's width and height (depth cameras: 512 to 1920)
    # workers: threads or processes of simulate, convert, score and leaderboard submit
    "workers": Range(1, 256),
    # split
    "folds": Range(2, 1000),
    "fold": Range(0, 999),
    # register
    "register_frames": Range(1, 1000),  # depth frames of the target per view
    # baseline
    "dims": Range(1, 8192),  # knn's PCA components
    # the models (train, predict, bench, ablate); run.json is held to the same ranges
    "latent": Range(1, 8192),
    "image_side": Range(16, 4096),  # the networks' square image side, each of width and height
    "points": Range(1, 1_000_000),  # per view
    "batch_size": Range(1, 4096),
    "epochs": Range(1, 1_000_000),
    "steps": Range(1, 10**9),  # --steps, --eval-every, --checkpoint-every
    "loader_workers": Range(0, 256),  # train's DataLoader workers
    "seed": Range(-(2**63), 2**63 - 1),
    "learning_rate": Range(0, 10, integer=False),
    "budget_minutes": Range(0, 1e7, integer=False),
    "bench_seconds": Range(0.1, 3600, integer=False),  # bench --seconds, per point count
}
MAX_LIST = 64
"""The most values a comma-separated list option takes (bench --points, ablate --image-res and --latent)."""


def shown(value: Any) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def range_problem(value: Any, bounds: Range) -> str | None:
    """Why ``value`` is outside ``bounds`` (or of the wrong type), as ``is X, outside [low, high]``; or None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"is {shown(value)}, not a number"
    if bounds.integer and not isinstance(value, int):
        return f"is {shown(value)}, not an integer"
    low_ok = value > bounds.low if bounds.exclusive else value >= bounds.low
    if not (math.isfinite(value) and low_ok and value <= bounds.high):
        low = f"({bounds.low:g}" if bounds.exclusive else f"[{bounds.low:g}"
        return f"is {shown(value)}, outside {low}, {bounds.high:g}]"
    return None


def _number(value: float) -> str:
    return f"{value:,}" if float(value).is_integer() and abs(value) < 1e18 else f"{value:g}"


def cap_problem(value: float, name: str) -> str | None:
    """Why the number ``value`` is outside ``CAPS[name]``: ``over the cap of 1,000,000`` and the like; or None."""
    bounds = CAPS[name]
    if not math.isfinite(value):
        return f"is not a finite number (the cap is {_number(bounds.high)})"
    if value > bounds.high:
        return f"is over the cap of {_number(bounds.high)}"
    if value < bounds.low or (bounds.exclusive and value == bounds.low):
        least = "more than" if bounds.exclusive else "at least"
        return f"is below the least allowed; give {least} {_number(bounds.low)}"
    return None
