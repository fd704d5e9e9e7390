"""``simulate``: one call from a configuration to a dataset file or a rig-style export."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from softprop_data._atomic import refuse_existing
from softprop_data.errors import OutputExistsError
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
    workers: int = 1,
) -> Path:
    """Simulate ``config`` into ``output``; an existing output is refused unless ``overwrite``.

    ``hdf5`` writes a softprop dataset of exactly synchronised frames; with ``truth`` it also
    carries, inside (format 1.1), the noiseless deformed body of every frame and each view's
    pixel classes (body / occluder / background). The other formats write the streams a real rig
    would have recorded, with a mapping file beside them and the exact stamps and capture times
    in ``truth.h5`` (``truth`` does not apply to them). A generation-2 configuration (a v2 preset)
    always writes its truth. ``workers`` > 1 renders an hdf5 output's sessions in that many processes (the
    same bytes as one).
    """
    truth = truth or config.generation == 2  # the v2 presets always carry their truth
    destination = Path(output)
    _refuse_existing(destination, fmt, overwrite)
    simulation = Simulation(config)
    if fmt == "hdf5":
        return write_dataset(
            simulation,
            destination,
            image_encoding=image_encoding,
            truth=truth,
            overwrite=overwrite,
            progress=progress,
            workers=workers,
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


def _refuse_existing(destination: Path, fmt: OutputFormat, overwrite: bool) -> None:
    refuse_existing(destination, overwrite)
    if fmt == "hdf5" and destination.is_dir():
        raise OutputExistsError(f"{destination} is a folder; give a file name for --format hdf5")
