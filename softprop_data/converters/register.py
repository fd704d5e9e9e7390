"""``register``: every external view's extrinsics by ICP on captures of a target, written to a new mapping.

Each view's first depth frames of the target are back-projected (cropped by the view's
``processing.range_mm`` when given, to leave the background out) and registered onto the
reference view from the mapping's ``T_world_view`` guesses (``capture.registration``). The new
mapping carries the transforms with their provenance (method ``icp``, fitness, inlier RMSE),
which ``convert`` then stores in ``/cameras/external/<view>``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import check_output_folder, refuse_existing_file, resolved_output
from softprop_data.capture.cleaning import crop_mask
from softprop_data.capture.depth import check_depth_size, depth_to_points
from softprop_data.capture.mapping import CaptureMapping, ViewMapping
from softprop_data.capture.mapping_writer import write_mapping
from softprop_data.capture.registration import RegisteredView, register_views
from softprop_data.converters.base import ReaderOptions, SourceReader
from softprop_data.converters.plan import plan_conversion, refuse_own_inputs
from softprop_data.converters.sources import open_session_reader
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import Registration
from softprop_data.records.messages import CameraInfo, DepthMessage

__all__ = ["register_extrinsics", "registrations_to_dict"]


def _target_cloud(
    reader: SourceReader, view: ViewMapping, info: CameraInfo, frames: int, where: str
) -> npt.NDArray[np.float64]:
    clouds = []
    for message in reader.messages([view.depth]):
        if not isinstance(message, DepthMessage):
            continue
        depth = np.asarray(message.depth)
        check_depth_size(depth, info.width, info.height, f"{where}: view {view.name}")
        points = depth_to_points(depth, message.depth_scale_mm, np.asarray(info.intrinsics)).points
        if view.processing is not None and view.processing.range_mm is not None:
            points = points[crop_mask(points, range_mm=view.processing.range_mm)]
        clouds.append(points)
        if len(clouds) == frames:
            break
    if not clouds or not sum(len(cloud) for cloud in clouds):
        raise ConversionError(f"{where}: view {view.name} has no depth of the target on {view.depth!r}; record it")
    return np.concatenate(clouds)


def _intrinsics(reader: SourceReader, mapping: CaptureMapping, where: str) -> dict[str, CameraInfo]:
    infos = reader.first_camera_infos({view.camera_info for view in mapping.views})
    for view in mapping.views:
        if view.camera_info not in infos:
            raise ConversionError(
                f"{where}: intrinsics missing for depth view {view.name}: no camera info message on "
                f"{view.camera_info!r}; record the calibration or fix the mapping"
            )
    return {view.name: infos[view.camera_info] for view in mapping.views}


def register_extrinsics(
    source: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    mapping_path: str | os.PathLike[str] | None = None,
    reference: str | None = None,
    frames: int = 5,
    max_distance_mm: float = 20.0,
    min_fitness: float = 0.5,
    overwrite: bool = False,
) -> dict[str, RegisteredView]:
    """Register the views of the target recording ``source``; write the updated mapping to ``output``.

    An existing ``output`` is refused (``OutputExistsError``) unless ``overwrite``; the mapping read, or
    another input, is refused even then (``SameFileError``): the registered mapping is a new file.
    """
    destination = resolved_output(Path(output))
    check_output_folder(destination)  # a file where its folder should be, a read-only folder: before any reading
    plan = plan_conversion([Path(source)], None if mapping_path is None else Path(mapping_path))
    refuse_own_inputs(destination, [Path(source)], plan)
    refuse_existing_file(destination, overwrite)
    mapping = plan.mapping
    if len(mapping.views) < 2:
        raise ConversionError(f"{source}: the mapping has {len(mapping.views)} view; registration needs at least two")
    reference = reference or mapping.views[0].name
    if reference not in {view.name for view in mapping.views}:
        raise ConversionError(
            f"{source}: no view {reference!r} to register onto; the mapping has {[v.name for v in mapping.views]}"
        )
    recording = plan.sessions[0].path
    where = str(recording)
    with open_session_reader(recording, mapping, ReaderOptions(mapping.source.length_unit)) as reader:
        available = {topic.topic for topic in reader.topics()}
        for view in mapping.views:
            for topic in (view.depth, view.camera_info):
                if topic not in available:
                    raise ConversionError(f"{where}: topic {topic!r} of view {view.name} is not in the recording")
        infos = _intrinsics(reader, mapping, where)
        clouds = {view.name: _target_cloud(reader, view, infos[view.name], frames, where) for view in mapping.views}
    initial = {view.name: np.asarray(view.T_world_view, dtype=np.float64) for view in mapping.views}
    try:
        found = register_views(clouds, initial, reference, max_distance_mm=max_distance_mm, min_fitness=min_fitness)
    except ConversionError as error:
        raise ConversionError(f"{where}: {error}") from error
    views = tuple(
        dataclasses.replace(
            view,
            T_world_view=found[view.name].T_world_view,
            registration=Registration("icp", found[view.name].fitness, found[view.name].rmse_mm),
        )
        for view in mapping.views
    )
    moved = _relocated(mapping, plan.folder, destination.parent)
    write_mapping(destination, dataclasses.replace(moved, views=views))
    return found


def registrations_to_dict(found: dict[str, RegisteredView]) -> dict[str, dict[str, object]]:
    """What ``register --json`` prints: per view, its transform, fitness, inlier RMSE and convergence."""
    return {
        view: {
            "T_world_view": result.T_world_view.tolist(),
            "fitness": result.fitness,
            "rmse_mm": result.rmse_mm,
            "converged": result.converged,
        }
        for view, result in found.items()
    }


def _relocated(mapping: CaptureMapping, old: Path, new: Path) -> CaptureMapping:
    """The mapping with its relative paths (prototype, rest shape, recordings) rewritten for a file in ``new``."""

    def moved(path: str) -> str:
        relative = Path(os.path.relpath((old / path).resolve(), new.resolve())).as_posix()
        if relative.startswith(".."):
            raise ConversionError(
                f"{new}: a mapping there could not reach {old / path} (mapping paths may not use '..'); "
                f"write the registered mapping into {old} or a folder above the recordings"
            )
        return relative

    body = dataclasses.replace(
        mapping.body,
        prototype=moved(mapping.body.prototype),
        rest_shape=None if mapping.body.rest_shape is None else moved(mapping.body.rest_shape),
    )
    sessions = tuple(dataclasses.replace(session, recording=moved(session.recording)) for session in mapping.sessions)
    return dataclasses.replace(mapping, body=body, sessions=sessions)
