"""Write a simulation straight to a softprop dataset, with an optional truth side file."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data._atomic import atomic_destination
from softprop_data.format.writer import HDF5_LIBVER, DatasetWriter
from softprop_data.simulate.simulator import Simulation, TruthSink

__all__ = ["CLOCK_TRUTH_FILE", "write_clock_truth", "write_dataset"]


class _TruthWriter:
    """Full deformed surfaces and per-pixel occlusion masks per frame, for tests of later stages.

    Layout: ``/faces`` (T, 3); per session ``/<session>/vertices`` (F, V, 3) float32 mm in the
    body frame, and ``/<session>/occlusion/<view>`` (F, Hd, Wd) bool (body hidden by a hand),
    all-false where the view was absent.
    """

    def __init__(self, file: h5py.File, simulation: Simulation) -> None:
        self.file = file
        self.simulation = simulation
        file.create_dataset("faces", data=simulation.body.rest.faces)
        file.attrs["body"] = simulation.body.name
        file.attrs["config_sha256"] = simulation.config.sha256()

    def session(self, index: int) -> TruthSink:
        simulation = self.simulation
        frames = simulation.frame_counts[index]
        group = self.file.create_group(simulation.session_ids[index])
        vertices = group.create_dataset(
            "vertices",
            shape=(frames, *simulation.body.rest.vertices.shape),
            dtype=np.float32,
            chunks=(1, *simulation.body.rest.vertices.shape),
            compression="gzip",
            compression_opts=1,
        )
        masks = {
            view.name: group.create_dataset(
                f"occlusion/{view.name}",
                shape=(frames, view.resolution[1], view.resolution[0]),
                dtype=bool,
                chunks=(1, view.resolution[1], view.resolution[0]),
                compression="gzip",
                compression_opts=1,
            )
            for view in simulation.views
        }

        def record(
            frame: int, deformed: npt.NDArray[np.floating[Any]], occlusion: dict[str, npt.NDArray[np.bool_]]
        ) -> None:
            vertices[frame] = deformed
            for name, mask in occlusion.items():
                masks[name][frame] = mask

        return record


def write_dataset(
    simulation: Simulation,
    path: str | os.PathLike[str],
    *,
    image_encoding: str = "raw",
    truth_path: str | os.PathLike[str] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Simulate every session into ``path`` (and the truth side file into ``truth_path``), atomically."""
    destination = Path(path)
    writer = DatasetWriter(
        destination,
        body=simulation.dataset_body(),
        cameras=simulation.cameras,
        views=simulation.views,
        normalization=simulation.normalization,
        source=simulation.source(),
        image_encoding=image_encoding,  # type: ignore[arg-type]
        compression_level=1,  # deflate level 1 keeps most of the ratio at a fraction of level 4's time
    )
    if truth_path is None:
        with writer:
            _write_sessions(simulation, writer, None, progress)
        return destination
    with atomic_destination(Path(truth_path)) as temporary, h5py.File(temporary, "w", libver=HDF5_LIBVER) as truth_file:
        truth = _TruthWriter(truth_file, simulation)
        with writer:
            _write_sessions(simulation, writer, truth, progress)
    return destination


def _write_sessions(
    simulation: Simulation, writer: DatasetWriter, truth: _TruthWriter | None, progress: Callable[[int], None] | None
) -> None:
    for index in range(simulation.config.sessions):
        record = truth.session(index) if truth is not None else None
        with writer.session(simulation.session_info(index)) as session:
            for frame in simulation.frames(index, record):
                session.append(frame)
                if progress is not None:
                    progress(1)


CLOCK_TRUTH_FILE = "truth.h5"


def write_clock_truth(simulation: Simulation, path: Path) -> None:
    """The exact timing an export hides: per session and sensor, each stamp and its true capture time.

    Layout: ``/<session>/<sensor>/stamp_ns`` and ``/<session>/<sensor>/true_ns`` (int64, in
    message order), with the sensor's clock model as attributes (``offset_ns``, ``jitter_ns``,
    ``drop_rate``); the root carries the simulator configuration's sha256.
    """
    config = simulation.config
    with h5py.File(path, "w", libver=HDF5_LIBVER) as file:
        file.attrs["config_sha256"] = config.sha256()
        file.attrs["rate_hz"] = config.rate_hz
        for index, session_id in enumerate(simulation.session_ids):
            for sensor, times in simulation.clock_truth(index).items():
                group = file.create_group(f"{session_id}/{sensor}")
                group.create_dataset("stamp_ns", data=np.asarray(times["stamp_ns"], dtype=np.int64))
                group.create_dataset("true_ns", data=np.asarray(times["true_ns"], dtype=np.int64))
                clock = (
                    config.internal_clock
                    if sensor in {camera.name for camera in simulation.cameras}
                    else config.kinect_clock
                )
                group.attrs["offset_ns"] = clock.offset_ns
                group.attrs["jitter_ns"] = clock.jitter_ns
                group.attrs["drop_rate"] = clock.drop_rate
