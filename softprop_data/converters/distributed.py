"""Conversion on a scheduler: with Dask, one session per task into a shard file, then one merged dataset.

Each task converts one recording with the ordinary pipeline into a one-session shard, in a hidden
folder beside the destination, and hashes the recording. The client then checks that the shards'
calibrations agree, copies their session groups (an HDF5 object copy: stored chunks as they are)
into a copy of the first shard, sets the normalization fitted to every shard's points and the
source hash of all recordings, re-hashes the content into the fingerprint, sets ``complete`` last
and renames the file onto the destination. The result equals a single-process conversion of the
same sources (sessions, stored bytes, normalization, source hash and fingerprint); only
``created_utc`` differs. The shard folder is removed whatever happens.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from softprop_data._atomic import temporary_sibling
from softprop_data.capture.registration import normalization_for
from softprop_data.converters.base import sha256_of_paths
from softprop_data.converters.pipeline import (
    MAPPING_FILE,
    ConversionResult,
    ConvertOptions,
    SessionPlan,
    convert,
    plan_conversion,
)
from softprop_data.errors import ConversionError, RecordError
from softprop_data.format.fingerprint import fingerprint_of_file
from softprop_data.format.reader import attribute_list, open_dataset
from softprop_data.format.writer import HDF5_LIBVER
from softprop_data.records.dataset import ExternalView, InternalCamera
from softprop_data.scheduler import Scheduler, dask_client, parse_scheduler, run_tasks

__all__ = ["ShardResult", "convert_shard", "convert_sources"]

_BLOCK_ROWS = 1 << 20
STOP_FILE = "stop"  # in the shard folder once a task failed: the tasks yet to start return at once
_STRING = h5py.string_dtype("utf-8")
Bounds = tuple[list[float], list[float]]


@dataclass(frozen=True)
class ShardResult:
    """What one conversion task sends back: its shard, the conversion's report, and sums over it."""

    path: str
    result: ConversionResult
    lines: tuple[str, ...]  # what the pipeline would have echoed for the session
    recording_sha256: str
    bounds: Bounds | None  # (low, high) over every stored point; None when no view has a point


def convert_sources(
    sources: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    *,
    scheduler: str | Scheduler = "local",
    workers: int = 2,
    mapping_path: str | os.PathLike[str] | None = None,
    options: ConvertOptions | None = None,
    progress: Callable[[int], None] | None = None,
    echo: Callable[[str], None] | None = None,
) -> ConversionResult:
    """:func:`~softprop_data.converters.convert` on ``scheduler``: ``local`` is that function as it is."""
    chosen = parse_scheduler(scheduler)
    if chosen.kind == "local":
        return convert(sources, output, mapping_path=mapping_path, options=options, progress=progress, echo=echo)
    options = options or ConvertOptions()
    paths = [Path(source).absolute() for source in sources]
    given_mapping = None if mapping_path is None else Path(mapping_path).absolute()
    destination = Path(output).absolute()
    _, folder, plans = plan_conversion(paths, given_mapping)
    _check_plans(plans, options, destination)
    mapping_file = given_mapping or folder / MAPPING_FILE
    destination.parent.mkdir(parents=True, exist_ok=True)
    # named like every temporary sibling, so that a later write to the destination clears it if this run is killed
    shards = temporary_sibling(destination)
    shards.mkdir()
    try:
        tasks = _tasks(paths, given_mapping, mapping_file, plans, options, shards)
        with dask_client(chosen, workers) as client:
            stop = (shards / STOP_FILE).touch
            results = run_tasks(client, "convert", convert_shard, tasks, _frames_done(progress), stop)
        if echo is not None:
            for line in (line for shard in results for line in shard.lines):
                echo(line)
        merged = _merge(results, plans, options, _source_sha256(mapping_file, results), destination)
        return dataclasses.replace(merged, path=Path(output))
    finally:
        shutil.rmtree(shards, ignore_errors=True)


def _frames_done(progress: Callable[[int], None] | None) -> Callable[[ShardResult], None] | None:
    if progress is None:
        return None
    advance = progress
    return lambda shard: advance(shard.result.frames)


def _check_plans(plans: Sequence[SessionPlan], options: ConvertOptions, destination: Path) -> None:
    """What the pipeline would refuse part-way, refused before any work."""
    if options.session_id is not None and len(plans) != 1:
        raise ConversionError(f"--session-id names one session, but {len(plans)} recordings were given; drop it")
    seen: set[str] = set()
    for plan in plans:
        if plan.session.id in seen:
            raise RecordError(
                f"{destination}: session {plan.session.id!r} was already written; give each session a new id"
            )
        seen.add(plan.session.id)


def _tasks(
    paths: Sequence[Path],
    given_mapping: Path | None,
    mapping_file: Path,
    plans: Sequence[SessionPlan],
    options: ConvertOptions,
    shards: Path,
) -> list[tuple[object, ...]]:
    """One task per session. A lone session converts from the sources as given (an export folder, a
    legacy folder), several from their own recording and the mapping that names them."""
    # the normalization is fitted over every shard at the merge, not per shard
    shard_options = dataclasses.replace(options, normalization="mapping")
    if len(plans) == 1:
        mapping = None if given_mapping is None else str(given_mapping)
        return [([str(path) for path in paths], mapping, str(plans[0].path), shard_options, str(shards / "00000.h5"))]
    return [
        ([str(plan.path)], str(mapping_file), str(plan.path), shard_options, str(shards / f"{index:05d}.h5"))
        for index, plan in enumerate(plans)
    ]


def convert_shard(
    sources: list[str], mapping: str | None, recording: str, options: ConvertOptions, shard: str
) -> ShardResult:
    """The task: convert one session into the dataset ``shard``, hash its recording, bound its points."""
    if (Path(shard).parent / STOP_FILE).exists():
        raise ConversionError(f"{recording}: not converted, because the conversion of another session failed")
    lines: list[str] = []
    result = convert(sources, shard, mapping_path=mapping, options=options, echo=lines.append)
    return ShardResult(
        str(result.path), result, tuple(lines), sha256_of_paths([Path(recording)]), _stored_bounds(result.path)
    )


def _stored_bounds(path: Path) -> Bounds | None:
    """The bounding box of every finite stored point, as the pipeline's data normalization sees them."""
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    with h5py.File(path, "r") as file:
        for session in file["sessions"].values():
            for view in session["clouds"].values():
                points = view["points"]
                for start in range(0, points.shape[0], _BLOCK_ROWS):
                    block = np.asarray(points[start : start + _BLOCK_ROWS], dtype=np.float64)
                    block = block[np.all(np.isfinite(block), axis=1)]
                    if len(block):
                        low, high = np.minimum(low, block.min(axis=0)), np.maximum(high, block.max(axis=0))
    if not np.all(np.isfinite(low)):
        return None
    return low.tolist(), high.tolist()


def _source_sha256(mapping_file: Path, shards: Sequence[ShardResult]) -> str:
    """The pipeline's source hash (the mapping's bytes, then each recording's hash in session order),
    from the hashes the tasks made."""
    digest = hashlib.sha256()
    if mapping_file.is_file():
        digest.update(mapping_file.read_bytes())
    for shard in shards:
        digest.update(shard.recording_sha256.encode("ascii"))
    return digest.hexdigest()


def _check_calibrations(shards: Sequence[ShardResult], plans: Sequence[SessionPlan]) -> None:
    with open_dataset(shards[0].path) as first:
        cameras, views = first.cameras, first.views
    for shard, plan in zip(shards[1:], plans[1:], strict=True):
        with open_dataset(shard.path) as other:
            pairs: list[tuple[InternalCamera | ExternalView | None, InternalCamera | ExternalView]]
            pairs = [(cameras.get(name), camera) for name, camera in other.cameras.items()]
            pairs += [(views.get(name), view) for name, view in other.views.items()]
            same_names = list(other.cameras) == list(cameras) and list(other.views) == list(views)
        for ours, theirs in pairs:
            if (
                not same_names
                or ours is None
                or tuple(ours.resolution) != tuple(theirs.resolution)
                or not np.allclose(ours.intrinsics, theirs.intrinsics)
            ):
                raise ConversionError(
                    f"{plan.path}: calibration of {theirs.name} differs from the first session's; "
                    "convert the sessions separately"
                )


def _merge(
    shards: Sequence[ShardResult],
    plans: Sequence[SessionPlan],
    options: ConvertOptions,
    source_sha256: str,
    destination: Path,
) -> ConversionResult:
    """The shards as one dataset at ``destination``, written beside it and renamed when complete."""
    _check_calibrations(shards, plans)
    temporary = temporary_sibling(destination)
    try:
        shutil.copyfile(shards[0].path, temporary)
        with h5py.File(temporary, "r+", libver=HDF5_LIBVER) as file:
            file.attrs["complete"] = False
            order = _copy_sessions(file, shards)
            bounds = [np.array(shard.bounds) for shard in shards if shard.bounds is not None]
            if options.normalization == "data" and bounds:
                center, scale = normalization_for(bounds)
                file["normalization/center"][...] = center
                file["normalization/scale"][()] = float(scale)
            file.attrs["source_sha256"] = source_sha256
            cameras = attribute_list(file["cameras/internal"].attrs["order"])
            views = attribute_list(file["cameras/external"].attrs["order"])
            fingerprint = fingerprint_of_file(file, cameras, views, order)
            file.attrs["fingerprint"] = fingerprint
            file.flush()
            file.attrs["complete"] = True
        with open(temporary, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, destination)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise ConversionError(
            f"{destination}: the merged dataset could not be written beside it ({error}); free space or choose "
            "another path, then rerun"
        ) from error
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return ConversionResult(
        destination,
        fingerprint,
        sum(shard.result.frames for shard in shards),
        {name: report for shard in shards for name, report in shard.result.reports.items()},
        tuple(bad for shard in shards for bad in shard.result.bad_messages),
    )


def _copy_sessions(file: h5py.File, shards: Sequence[ShardResult]) -> list[str]:
    """Copy every later shard's sessions into ``file`` (the first shard's copy); the session order."""
    order = attribute_list(file["sessions"].attrs["order"])
    for shard in shards[1:]:
        with h5py.File(shard.path, "r") as source:
            for session in attribute_list(source["sessions"].attrs["order"]):
                source.copy(source[f"sessions/{session}"], file["sessions"], name=session)
                order.append(session)
    file["sessions"].attrs["order"] = np.array(order, dtype=_STRING)
    return order
