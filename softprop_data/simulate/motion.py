"""Smooth, seeded motion: each degree of freedom is a sum of sinusoids, a function of time.

Being a function of continuous time (not a per-frame random walk) lets every sensor sample the
same motion at its own clock, which is what makes synchronisation a real problem downstream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Operator", "SmoothSignal", "frame_counts", "make_operators"]


class SmoothSignal:
    """``dims`` smooth signals in [-1, 1]; ``speed`` scales every frequency."""

    def __init__(self, rng: np.random.Generator, dims: int, speed: float = 1.0, components: int = 4) -> None:
        self.frequencies = rng.uniform(0.05, 0.6, size=(dims, components)) * speed  # Hz
        self.phases = rng.uniform(0.0, 2.0 * np.pi, size=(dims, components))
        weights = rng.uniform(0.3, 1.0, size=(dims, components))
        self.weights = weights / np.linalg.norm(weights, axis=1, keepdims=True)

    def __call__(self, time_s: float) -> npt.NDArray[np.float64]:
        waves = np.sin(2.0 * np.pi * self.frequencies * time_s + self.phases)
        # unit-norm weights give a standard deviation of about 0.7; tanh saturates it smoothly into (-1, 1)
        return np.asarray(np.tanh(1.3 * (self.weights * waves).sum(axis=1)))


@dataclass(frozen=True)
class Operator:
    """Who moved the body in a session: how fast, how far, and (balloon) how many hands."""

    name: str
    speed: float  # frequency scale
    amplitude: float  # 0..1 share of the full range of motion
    hands: int  # 1..3, used by the balloon

    def to_metadata(self) -> dict[str, float | int | str]:
        return {
            "operator": self.name,
            "speed": round(self.speed, 4),
            "amplitude": round(self.amplitude, 4),
            "hands": self.hands,
        }


_NAMES = ("ada", "ben", "chen", "dara", "emil", "fatima", "gus", "hana", "ivo", "jun", "kai", "lea")


def make_operators(rng: np.random.Generator, count: int) -> list[Operator]:
    """One operator per session, each with its own motion statistics."""
    operators = []
    for index in range(count):
        operators.append(
            Operator(
                name=_NAMES[index % len(_NAMES)] + ("" if index < len(_NAMES) else str(index // len(_NAMES))),
                speed=float(rng.uniform(0.6, 1.6)),
                amplitude=float(rng.uniform(0.65, 1.0)),
                hands=int(1 + index % 3),
            )
        )
    return operators


def frame_counts(total: int, sessions: int) -> list[int]:
    """Frames of each session: ``total`` shared out, the first sessions taking one more."""
    base, extra = divmod(total, sessions)
    return [base + (1 if index < extra else 0) for index in range(sessions)]
