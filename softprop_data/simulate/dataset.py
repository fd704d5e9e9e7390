"""Write a simulation straight to a softprop dataset, with an optional truth side file, or its clock truth."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

from softprop_data.format.truth import FrameTruthSink, FrameTruthWriter, SensorClockTruth, frame_truth_file
from softprop_data.format.truth import write_clock_truth as write_clock_truth_file
from softprop_data.format.writer import DatasetWriter
from softprop_data.simulate.simulator import Simulation

__all__ = ["CLOCK_TRUTH_FILE", "TRUTH_SUFFIX", "frame_truth_path", "write_clock_truth", "write_dataset"]

TRUTH_SUFFIX = ".truth.h5"
CLOCK_TRUTH_FILE = "truth.h5"


def frame_truth_path(dataset: Path) -> Path:
    """Where the frame truth of ``dataset`` goes: ``<dataset>.truth.h5`` beside it."""
    return dataset.with_name(dataset.name + TRUTH_SUFFIX)


def write_dataset(
    simulation: Simulation,
    path: str | os.PathLike[str],
    *,
    image_encoding: str = "raw",
    truth_path: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Simulate every session into ``path`` (and the truth side file into ``truth_path``), atomically.

    An existing ``path`` is refused unless ``overwrite``.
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
    truth: contextlib.AbstractContextManager[FrameTruthWriter | None] = contextlib.nullcontext()
    if truth_path is not None:
        body = simulation.body
        truth = frame_truth_file(Path(truth_path), body.rest.faces, body.name, simulation.config.sha256())
    with truth as truth_writer, writer:
        _write_sessions(simulation, writer, truth_writer, progress)
    return destination


def _session_truth(simulation: Simulation, truth: FrameTruthWriter, index: int) -> FrameTruthSink:
    views = {view.name: view.resolution for view in simulation.views}
    shape = simulation.body.rest.vertices.shape
    return truth.session(simulation.session_ids[index], simulation.frame_counts[index], (shape[0], shape[1]), views)


def _write_sessions(
    simulation: Simulation,
    writer: DatasetWriter,
    truth: FrameTruthWriter | None,
    progress: Callable[[int], None] | None,
) -> None:
    for index in range(simulation.config.sessions):
        record = _session_truth(simulation, truth, index) if truth is not None else None
        with writer.session(simulation.session_info(index)) as session:
            for frame in simulation.frames(index, record):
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
