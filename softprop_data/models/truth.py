"""Truth supervision (``--supervision truth``): area samples of each frame's noiseless truth surface.

The truth of a frame (format 1.1 ``/sessions/S/truth``) is the rest mesh's vertices deformed, over
``/body/rest_faces``, in the body frame. ``check_truth`` refuses, before anything is trained, frames
whose session stores none or whose ``present`` flag is false. ``FrameDataset`` draws the samples
by area (``metrics.oracle.sample_surface``) from ``truth_seed``: (seed + epoch, frame uid) alone,
as the clouds' samples are drawn, so workers, repeated epochs and resumes agree.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

from softprop_data.errors import UsageError
from softprop_data.format.reader import SoftPropDataset
from softprop_data.models.errors import ModelError
from softprop_data.models.placement import sessions_of

__all__ = ["MissingTruthError", "check_truth", "truth_seed"]

_ADVICE = "simulate with --truth (format 1.1), or train with --supervision clouds"


class MissingTruthError(ModelError, UsageError):
    """``--supervision truth`` on frames that carry no truth (bad usage for these data: the CLI exits 2)."""


def check_truth(dataset: SoftPropDataset, indices: Sequence[int], uids: Sequence[str]) -> None:
    """``MissingTruthError`` naming the HDF5 path and the first of these frames without truth."""
    located = sessions_of(dataset, indices)
    for session in dict.fromkeys(session for session, _ in located):
        rows = [row for row, (frame_session, _) in enumerate(located) if frame_session == session]
        locals_ = [located[row][1] for row in rows]
        start, stop = min(locals_), max(locals_) + 1
        block = dataset.truth_block(session, start, stop)
        if block is None:
            raise MissingTruthError(
                f"{dataset.path}: /sessions/{session}/truth is absent, but frame {uids[rows[0]]} is to be "
                f"trained on with --supervision truth; {_ADVICE}"
            )
        for row, local in zip(rows, locals_, strict=True):
            if not bool(block[1][local - start]):
                raise MissingTruthError(
                    f"{dataset.path}: /sessions/{session}/truth/present is false for frame {uids[row]} "
                    f"(held out of this file), so --supervision truth has nothing to learn from; {_ADVICE}"
                )


def truth_seed(seed: int, uid: str) -> int:
    """A seed from the text of its inputs, like the clouds' (sha256, not Python's salted hash)."""
    digest = hashlib.sha256(f"softprop-truth/{seed}/{uid}".encode()).digest()
    return int.from_bytes(digest[:8], "little")
