"""``simulate``: one call from a configuration to a dataset file or a rig-style export."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from softprop_data._atomic import refuse_existing, refuse_without_room, resolved_output
from softprop_data.errors import OutputExistsError
from softprop_data.simulate.dataset import CLOCK_TRUTH_FILE, write_clock_truth, write_dataset
from softprop_data.simulate.simulator import Simulation, SimulationConfig

__all__ = ["FORMATS", "OutputFormat", "least_output_bytes", "simulate"]

OutputFormat = Literal["hdf5", "raw", "rosbag1", "rosbag2", "mcap", "lcm"]
FORMATS: tuple[str, ...] = ("hdf5", "raw", "rosbag1", "rosbag2", "mcap", "lcm")
_POINT_BYTES = 3
"""The least a stored point takes in a dataset: 12 bytes of float32, deflated to no less than a quarter."""
_POINT_SHARE = 1 / 16
"""The least share of a depth image's pixels that a frame's cloud holds (up to ``max_points``)."""
_IMAGE_SHARE = {"raw": 1 / 2, "png": 1 / 4, "jpeg": 1 / 32}
"""The least share of an internal image's pixel bytes a dataset stores, by encoding (measured: 0.85, 0.55, 0.11)."""
_EXPORT_DEPTH_SHARE = 1 / 4
"""The least share of a depth image's bytes an export stores (raw: 16-bit PNG, measured 0.4 with the colour; bags 1)."""
_ROOM_ADVICE = "ask for less: fewer --frames, a smaller --image-size or --depth-size"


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
    destination = resolved_output(Path(output))
    _refuse_existing(destination, fmt, overwrite)
    simulation = Simulation(config)
    refuse_without_room(destination, least_output_bytes(simulation, fmt, image_encoding), _ROOM_ADVICE)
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


def least_output_bytes(simulation: Simulation, fmt: OutputFormat, image_encoding: str = "raw") -> int:
    """A low estimate of the bytes ``simulate`` writes, from the options alone: frames times what a frame stores.

    A dataset frame holds a cloud and each internal camera's image; an export frame a depth image (with its
    colour) and the internal images as PNG. The shares are below every measured one (from 16x16 images and
    48x36 depth to 512x512 and 1024x768), so an output this estimate does not fit certainly does not fit.
    """
    config = simulation.config
    width, height = config.image_size
    images = len(simulation.cameras) * width * height * 3
    depth_pixels = config.depth_size[0] * config.depth_size[1]
    if fmt == "hdf5":
        cloud = min(config.max_points, depth_pixels * _POINT_SHARE) * _POINT_BYTES
        per_frame = cloud + images * _IMAGE_SHARE.get(image_encoding, min(_IMAGE_SHARE.values()))
    else:
        per_frame = depth_pixels * 2 * _EXPORT_DEPTH_SHARE + images * _IMAGE_SHARE["jpeg"]
    return int(config.frames * per_frame)


def _refuse_existing(destination: Path, fmt: OutputFormat, overwrite: bool) -> None:
    refuse_existing(destination, overwrite)
    if fmt == "hdf5" and destination.is_dir():
        raise OutputExistsError(f"{destination} is a folder; give a file name for --format hdf5")
