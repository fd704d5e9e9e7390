"""The clock truth of a simulator export (``truth.h5`` in the export folder): what its streams hide.

Plain HDF5 (not a softprop dataset), kept for tests of the converters: ``/<session>/<sensor>/stamp_ns``
and ``true_ns`` (int64, in message order), with the sensor's clock model as attributes (``offset_ns``,
``jitter_ns``, ``drop_rate``); the root carries the simulator configuration's sha256 and the frame rate.

The frame truth of a simulated dataset (the deformed body, the pixel classes) lives in the dataset
itself since format 1.1 (``/sessions/{s}/truth``, ``clouds/{view}/pixel_class``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from softprop_data.format.writer import HDF5_LIBVER

__all__ = ["SensorClockTruth", "write_clock_truth"]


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
