"""``simulate``: one call from a configuration to a dataset file or a rig-style export."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from softprop_data.simulate.dataset import CLOCK_TRUTH_FILE, write_clock_truth, write_dataset
from softprop_data.simulate.simulator import Simulation, SimulationConfig

__all__ = ["FORMATS", "OutputFormat", "simulate"]

OutputFormat = Literal["hdf5", "raw", "rosbag1", "rosbag2", "mcap", "lcm"]
FORMATS: tuple[str, ...] = ("hdf5", "raw", "rosbag1", "rosbag2", "mcap", "lcm")


def simulate(
    config: SimulationConfig,
    output: str | os.PathLike[str],
    fmt: OutputFormat = "hdf5",
    *,
    overwrite: bool = False,
    truth: bool = False,
    image_encoding: str = "raw",
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Simulate ``config`` into ``output``.

    ``hdf5`` writes a softprop dataset of exactly synchronised frames (and, with ``truth``, the
    full deformed surfaces and occlusion masks in ``<output>.truth.h5``). The other formats write
    the streams a real rig would have recorded, with a mapping file beside them and the exact
    stamps and capture times in ``truth.h5``.
    """
    simulation = Simulation(config)
    destination = Path(output)
    if fmt == "hdf5":
        truth_path = destination.with_name(destination.name + ".truth.h5") if truth else None
        return write_dataset(
            simulation, destination, image_encoding=image_encoding, truth_path=truth_path, progress=progress
        )
    from softprop_data.simulate.export import export_recording

    sessions = [simulation.recording(index) for index in range(config.sessions)]
    return export_recording(
        destination,
        fmt,
        simulation.rig(),
        sessions,
        source_sha256=config.sha256(),
        overwrite=overwrite,
        progress=progress,
        side_files={CLOCK_TRUTH_FILE: functools.partial(write_clock_truth, simulation)},
    )
