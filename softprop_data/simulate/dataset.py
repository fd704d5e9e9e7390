"""Write a simulation straight to a softprop dataset (with its truth where asked), or an export's clock truth."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

from softprop_data.format.truth import SensorClockTruth
from softprop_data.format.truth import write_clock_truth as write_clock_truth_file
from softprop_data.format.writer import DatasetWriter
from softprop_data.records.dataset import Frame
from softprop_data.simulate.parallel import ParallelSessions
from softprop_data.simulate.simulator import Simulation

__all__ = ["CLOCK_TRUTH_FILE", "write_clock_truth", "write_dataset"]

CLOCK_TRUTH_FILE = "truth.h5"


def write_dataset(
    simulation: Simulation,
    path: str | os.PathLike[str],
    *,
    image_encoding: str = "raw",
    truth: bool = False,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
) -> Path:
    """Simulate every session into ``path``, atomically; ``workers`` > 1 renders sessions in that many
    processes (:mod:`softprop_data.simulate.parallel`), which writes the same bytes.

    With ``truth`` the dataset carries, per frame, the noiseless deformed body (``/sessions/{s}/truth``,
    vertices of ``/body/rest_shape`` and ``rest_faces``) and, per view, the exact pixel classes
    (``clouds/{view}/pixel_class``) in place of the visibility masks (format 1.1). Without it the
    file is what it always was (format 1.0, byte for byte under ``SOURCE_DATE_EPOCH``); the content
    fingerprint is the same either way. An existing ``path`` is refused unless ``overwrite``.
    """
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
        overwrite=overwrite,
    )
    with writer:
        if workers > 1 and simulation.config.sessions > 1:
            with ParallelSessions(simulation.config, truth, workers) as parallel:
                _write_sessions(simulation, writer, parallel.frames, progress)
        else:
            _write_sessions(simulation, writer, lambda index: simulation.frames(index, truth), progress)
    return destination


def _write_sessions(
    simulation: Simulation,
    writer: DatasetWriter,
    frames: Callable[[int], Iterator[Frame]],
    progress: Callable[[int], None] | None,
) -> None:
    """Every session's ``frames(index)`` through ``writer``; its own function so that no session's HDF5 objects
    are still referenced when the writer closes the file (open objects change the bytes HDF5 writes)."""
    for index in range(simulation.config.sessions):
        with writer.session(simulation.session_info(index)) as session:
            for frame in frames(index):
                session.append(frame)
                if progress is not None:
                    progress(1)


def write_clock_truth(simulation: Simulation, path: Path) -> None:
    """The exact timing an export hides: per session and sensor, each stamp and its true capture time."""
    config = simulation.config
    write_clock_truth_file(path, config.sha256(), config.rate_hz, _clock_truths(simulation))


def _clock_truths(simulation: Simulation) -> Iterator[tuple[str, Mapping[str, SensorClockTruth]]]:
    config = simulation.config
    cameras = {camera.name for camera in simulation.cameras}
    for index, session_id in enumerate(simulation.session_ids):
        sensors = {}
        for sensor, times in simulation.clock_truth(index).items():
            clock = config.internal_clock if sensor in cameras else config.kinect_clock
            sensors[sensor] = SensorClockTruth(
                times["stamp_ns"], times["true_ns"], clock.offset_ns, clock.jitter_ns, clock.drop_rate
            )
        yield session_id, sensors
