"""The simulator's truth side files: what a dataset or an export hides, kept for tests of later stages.

Two layouts, both plain HDF5 (not softprop datasets):

- the frame truth beside a dataset (``<dataset>.truth.h5``): ``/faces`` (T, 3); per session
  ``/<session>/vertices`` (F, V, 3) float32 mm in the body frame, and ``/<session>/occlusion/<view>``
  (F, Hd, Wd) bool (body hidden by a hand), all-false where the view was absent; the root carries the
  body's name and the simulator configuration's sha256;
- the clock truth of an export (``truth.h5``): ``/<session>/<sensor>/stamp_ns`` and ``true_ns`` (int64,
  in message order), with the sensor's clock model as attributes (``offset_ns``, ``jitter_ns``,
  ``drop_rate``); the root carries the configuration's sha256 and the frame rate.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data._atomic import atomic_destination
from softprop_data.format.writer import HDF5_LIBVER

__all__ = ["FrameTruthSink", "FrameTruthWriter", "SensorClockTruth", "frame_truth_file", "write_clock_truth"]

FrameTruthSink = Callable[[int, npt.NDArray[np.floating[Any]], dict[str, npt.NDArray[np.bool_]]], None]
"""Receives, per frame of a session: its index, the deformed vertices, and occlusion masks per view."""


def _chunked(group: h5py.Group, name: str, shape: tuple[int, ...], dtype: Any) -> h5py.Dataset:
    """One chunk per frame, deflate level 1."""
    return group.create_dataset(
        name, shape=shape, dtype=dtype, chunks=(1, *shape[1:]), compression="gzip", compression_opts=1
    )


class FrameTruthWriter:
    """Writes the frame truth of one simulation into an open file, session by session."""

    def __init__(self, file: h5py.File, faces: npt.NDArray[np.integer[Any]], body: str, config_sha256: str) -> None:
        self.file = file
        file.create_dataset("faces", data=faces)
        file.attrs["body"] = body
        file.attrs["config_sha256"] = config_sha256

    def session(
        self, session_id: str, frames: int, vertices: tuple[int, int], views: Mapping[str, tuple[int, int]]
    ) -> FrameTruthSink:
        """The sink of session ``session_id``: ``frames`` frames of ``vertices`` (V, 3), a mask per view (W, H)."""
        group = self.file.create_group(session_id)
        stored = _chunked(group, "vertices", (frames, *vertices), np.float32)
        masks = {
            name: _chunked(group, f"occlusion/{name}", (frames, height, width), bool)
            for name, (width, height) in views.items()
        }

        def record(
            frame: int, deformed: npt.NDArray[np.floating[Any]], occlusion: dict[str, npt.NDArray[np.bool_]]
        ) -> None:
            stored[frame] = deformed
            for name, mask in occlusion.items():
                masks[name][frame] = mask

        return record


@contextlib.contextmanager
def frame_truth_file(
    path: Path, faces: npt.NDArray[np.integer[Any]], body: str, config_sha256: str
) -> Iterator[FrameTruthWriter]:
    """A frame truth writer onto ``path``, which appears only when the block finishes without error."""
    with atomic_destination(path) as temporary, h5py.File(temporary, "w", libver=HDF5_LIBVER) as file:
        yield FrameTruthWriter(file, faces, body, config_sha256)


@dataclass(frozen=True)
class SensorClockTruth:
    """One sensor of one session: each stamp, its true capture time, and the sensor's clock model."""

    stamp_ns: list[int]
    true_ns: list[int]
    offset_ns: int
    jitter_ns: float
    drop_rate: float


def write_clock_truth(
    path: Path, config_sha256: str, rate_hz: float, sessions: Iterable[tuple[str, Mapping[str, SensorClockTruth]]]
) -> None:
    """Write the clock truth of an export, ``(session id, {sensor: truth})`` in order, to ``path``."""
    with h5py.File(path, "w", libver=HDF5_LIBVER) as file:
        file.attrs["config_sha256"] = config_sha256
        file.attrs["rate_hz"] = rate_hz
        for session_id, sensors in sessions:
            for sensor, truth in sensors.items():
                group = file.create_group(f"{session_id}/{sensor}")
                group.create_dataset("stamp_ns", data=np.asarray(truth.stamp_ns, dtype=np.int64))
                group.create_dataset("true_ns", data=np.asarray(truth.true_ns, dtype=np.int64))
                group.attrs["offset_ns"] = truth.offset_ns
                group.attrs["jitter_ns"] = truth.jitter_ns
                group.attrs["drop_rate"] = truth.drop_rate
