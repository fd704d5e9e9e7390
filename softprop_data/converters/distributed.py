"""Conversion on a scheduler: with Dask, one session per task into a shard file, then one merged dataset.

Each task converts one recording with the ordinary pipeline into a one-session shard, in a hidden
folder beside the destination, and hashes the recording and bounds its points. The client then
checks that the shards' calibrations agree, fits the normalization to every shard's points and
has ``format.merge`` copy the shards' sessions into one dataset with the source hash of all
recordings and a fresh fingerprint. The result equals a single-process conversion of the same
sources (sessions, stored bytes, normalization, source hash and fingerprint); only
``created_utc`` differs. The shard folder is removed whatever happens.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from softprop_data._atomic import refuse_existing, temporary_sibling
from softprop_data.capture.registration import normalization_for
from softprop_data.converters.base import sha256_of_paths
from softprop_data.converters.pipeline import ConversionResult, convert
from softprop_data.converters.plan import (
    ConversionPlan,
    ConvertOptions,
    SessionPlan,
    plan_conversion,
    refuse_own_inputs,
)
from softprop_data.errors import ConversionError, RecordError
from softprop_data.format.merge import PointBounds, merge_shards, stored_bounds
from softprop_data.format.reader import open_dataset
from softprop_data.records.dataset import ExternalView, InternalCamera, Normalization
from softprop_data.scheduler import Scheduler, dask_client, parse_scheduler, run_tasks

__all__ = ["ShardJob", "ShardResult", "convert_shard", "convert_sources"]

STOP_FILE = "stop"  # in the shard folder once a task failed: the tasks yet to start return at once


@dataclass(frozen=True)
class ShardJob:
    """One conversion task: the sources and mapping as ``convert`` takes them, the recording, the shard."""

    sources: tuple[str, ...]
    mapping: str | None
    recording: str  # the one recording the shard holds, hashed for the dataset's source hash
    options: ConvertOptions
    shard: str


@dataclass(frozen=True)
class ShardResult:
    """What one conversion task sends back: its shard, the conversion's report, and sums over it."""

    path: str
    result: ConversionResult
    lines: tuple[str, ...]  # what the pipeline would have echoed for the session
    recording_sha256: str
    bounds: PointBounds | None  # over every stored point; None when no view has a point


def convert_sources(
    sources: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    *,
    scheduler: str | Scheduler = "local",
    workers: int = 2,
    mapping_path: str | os.PathLike[str] | None = None,
    options: ConvertOptions | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    echo: Callable[[str], None] | None = None,
) -> ConversionResult:
    """:func:`~softprop_data.converters.convert` on ``scheduler``: ``local`` is that function as it is."""
    chosen = parse_scheduler(scheduler)
    if chosen.kind == "local":
        return convert(
            sources,
            output,
            mapping_path=mapping_path,
            options=options,
            overwrite=overwrite,
            progress=progress,
            echo=echo,
        )
    destination = Path(output).absolute()
    options = options or ConvertOptions()
    paths = [Path(source).absolute() for source in sources]
    given_mapping = None if mapping_path is None else Path(mapping_path).absolute()
    plan = plan_conversion(paths, given_mapping, options)
    refuse_own_inputs(destination, paths, plan)
    refuse_existing(Path(output), overwrite)
    _check_unique_sessions(plan.sessions, destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    # named like every temporary sibling, so that a later write to the destination clears it if this run is killed
    shards = temporary_sibling(destination)
    shards.mkdir()
    try:
        jobs = [(job,) for job in _jobs(paths, given_mapping, plan, options, shards)]
        with dask_client(chosen, workers) as client:
            stop = (shards / STOP_FILE).touch
            results = run_tasks(client, "convert", convert_shard, jobs, _frames_done(progress), stop)
        if echo is not None:
            for line in (line for shard in results for line in shard.lines):
                echo(line)
        merged = _merge(results, plan, options, destination, overwrite)
        return dataclasses.replace(merged, path=Path(output))
    finally:
        shutil.rmtree(shards, ignore_errors=True)


def _frames_done(progress: Callable[[int], None] | None) -> Callable[[ShardResult], None] | None:
    if progress is None:
        return None
    advance = progress
    return lambda shard: advance(shard.result.frames)


def _check_unique_sessions(sessions: Sequence[SessionPlan], destination: Path) -> None:
    """What the writer would refuse part-way, refused before any work."""
    seen: set[str] = set()
    for session in sessions:
        if session.info.id in seen:
            raise RecordError(
                f"{destination}: session {session.info.id!r} was already written; give each session a new id"
            )
        seen.add(session.info.id)


def _jobs(
    paths: Sequence[Path], given_mapping: Path | None, plan: ConversionPlan, options: ConvertOptions, shards: Path
) -> list[ShardJob]:
    """One job per session. A lone session converts from the sources as given (an export folder, a
    legacy folder), several from their own recording and the mapping that names them."""
    # the normalization is fitted over every shard at the merge, not per shard
    shard_options = dataclasses.replace(options, normalization="mapping")
    if len(plan.sessions) == 1:
        mapping = None if given_mapping is None else str(given_mapping)
        recording = str(plan.sessions[0].path)
        return [ShardJob(tuple(map(str, paths)), mapping, recording, shard_options, str(shards / "00000.h5"))]
    return [
        ShardJob(
            (str(session.path),),
            str(plan.mapping_file),
            str(session.path),
            shard_options,
            str(shards / f"{index:05d}.h5"),
        )
        for index, session in enumerate(plan.sessions)
    ]


def convert_shard(job: ShardJob) -> ShardResult:
    """The task: convert one session into the dataset ``job.shard``, hash its recording, bound its points."""
    if (Path(job.shard).parent / STOP_FILE).exists():
        raise ConversionError(f"{job.recording}: not converted, because the conversion of another session failed")
    lines: list[str] = []
    result = convert(job.sources, job.shard, mapping_path=job.mapping, options=job.options, echo=lines.append)
    return ShardResult(
        str(result.path), result, tuple(lines), sha256_of_paths([Path(job.recording)]), stored_bounds(result.path)
    )


def _check_calibrations(shards: Sequence[ShardResult], sessions: Sequence[SessionPlan]) -> None:
    with open_dataset(shards[0].path) as first:
        cameras, views = first.cameras, first.views
    for shard, session in zip(shards[1:], sessions[1:], strict=True):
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
                    f"{session.path}: calibration of {theirs.name} differs from the first session's; "
                    "convert the sessions separately"
                )


def _merge(
    shards: Sequence[ShardResult], plan: ConversionPlan, options: ConvertOptions, destination: Path, overwrite: bool
) -> ConversionResult:
    """The shards as one dataset at ``destination``, with the normalization fitted to all their points."""
    _check_calibrations(shards, plan.sessions)
    normalization = None
    bounds = [np.array(shard.bounds) for shard in shards if shard.bounds is not None]
    if options.normalization == "data" and bounds:
        center, scale = normalization_for(bounds)
        normalization = Normalization(center, scale)
    fingerprint = merge_shards(
        [shard.path for shard in shards],
        destination,
        source_sha256=plan.source_sha256(shard.recording_sha256 for shard in shards),
        normalization=normalization,
        overwrite=overwrite,
    )
    return ConversionResult(
        destination,
        fingerprint,
        sum(shard.result.frames for shard in shards),
        {name: report for shard in shards for name, report in shard.result.reports.items()},
        tuple(bad for shard in shards for bad in shard.result.bad_messages),
    )
