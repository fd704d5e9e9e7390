"""The conversion: recordings + mapping -> synchronised messages -> body-frame records -> a softprop file.

One recording becomes one session. ``plan_conversion`` says which recording becomes which
session; for each, a ``SessionConverter`` reads its messages, synchronises them and assembles
body-frame records (``capture.assembly``); ``DatasetWriter`` writes, atomically, so a failure
leaves the destination as it was. The conversion streams: memory stays bounded however long the
recording is.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from softprop_data._atomic import refuse_existing
from softprop_data.capture.mapping import MAX_POINTS
from softprop_data.capture.ply import read_ply
from softprop_data.capture.registration import normalization_for
from softprop_data.converters.base import BadMessage
from softprop_data.converters.plan import (
    ConversionPlan,
    ConvertOptions,
    SessionPlan,
    plan_conversion,
    refuse_own_inputs,
)
from softprop_data.converters.session import Calibration, SessionConverter
from softprop_data.converters.sync import SyncReport
from softprop_data.errors import ConversionError, RecordError
from softprop_data.format.session_writer import SessionWriter
from softprop_data.format.writer import DatasetWriter
from softprop_data.records.dataset import Body, Frame, Normalization, SourceInfo

__all__ = ["ConversionResult", "convert"]


@dataclass(frozen=True)
class ConversionResult:
    path: Path
    fingerprint: str
    frames: int
    reports: dict[str, SyncReport]
    bad_messages: tuple[BadMessage, ...] = ()

    def to_dict(self) -> dict[str, object]:
        """What ``convert --json`` prints."""
        return {
            "output": str(self.path),
            "frames": self.frames,
            "fingerprint": self.fingerprint,
            "sessions": {name: report.to_dict() for name, report in self.reports.items()},
            "bad_messages": [vars(bad) for bad in self.bad_messages],
        }


def convert(
    sources: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    *,
    mapping_path: str | os.PathLike[str] | None = None,
    options: ConvertOptions | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    echo: Callable[[str], None] | None = None,
) -> ConversionResult:
    """Convert recordings (or one export folder) into the softprop dataset ``output``.

    An existing ``output`` is refused (``OutputExistsError``) unless ``overwrite``, and then
    replaced only once the new dataset is complete; one that is an input (a source, the mapping, a
    file of a recording) is refused even then (``SameFileError``).
    """
    destination = Path(output)
    options = options or ConvertOptions()
    given_mapping = None if mapping_path is None else Path(mapping_path)
    paths = [Path(source) for source in sources]
    plan = plan_conversion(paths, given_mapping, options)
    refuse_own_inputs(destination, paths, plan)
    refuse_existing(destination, overwrite)
    return _Conversion(plan, options, destination, overwrite, progress, echo).run()


class _Conversion:
    """The sessions of one plan, written one after the other into one dataset."""

    def __init__(
        self,
        plan: ConversionPlan,
        options: ConvertOptions,
        destination: Path,
        overwrite: bool,
        progress: Callable[[int], None] | None,
        echo: Callable[[str], None] | None,
    ) -> None:
        self.plan = plan
        self.options = options
        self.destination = destination
        self.overwrite = overwrite
        self.progress = progress
        self.echo = echo
        self.bad: list[BadMessage] = []
        self.reports: dict[str, SyncReport] = {}
        self.bounds: list[npt.NDArray[np.float32]] = []
        self.writer: DatasetWriter | None = None
        self.first: Calibration | None = None

    def run(self) -> ConversionResult:
        source = SourceInfo(self.plan.mapping.source.kind, self.plan.source_sha256())
        try:
            for session in self.plan.sessions:
                with SessionConverter(session, self.plan.mapping, self.options, self.bad) as converter:
                    self._convert_session(converter, source)
            if self.writer is None:
                raise ConversionError(
                    f"{self.plan.folder}: the mapping lists no session to convert; "
                    "add a [sessions.<id>] table naming the recording"
                )
            if self.options.normalization == "data" and self.bounds:
                center, scale = normalization_for(self.bounds)
                self.writer.set_normalization(Normalization(center, scale))
            fingerprint, frames = self.writer.fingerprint, self.writer.frame_count
            path = self.writer.close()
        except BaseException:
            if self.writer is not None:
                self.writer.abort()
            raise
        return ConversionResult(path, fingerprint, frames, self.reports, tuple(self.bad))

    def _convert_session(self, converter: SessionConverter, source: SourceInfo) -> None:
        converter.check_topics()
        calibration = converter.calibration()
        if self.writer is None:
            self.first = calibration
            self.writer = self._open_writer(source, converter, calibration)
        elif self.first is not None:
            self.first.check_same(calibration, str(converter.plan.path))
        report = self._write_session(self.writer, converter, calibration)
        self.reports[converter.plan.info.id] = report
        self.bounds += converter.bounds
        if self.echo is not None:
            self._echo_session(self.echo, converter, report)

    def _open_writer(self, source: SourceInfo, converter: SessionConverter, calibration: Calibration) -> DatasetWriter:
        mapping = self.plan.mapping
        prototype = _prototype(self.plan, converter, calibration, self.options.prototype_points)
        return DatasetWriter(
            self.destination,
            body=_body(self.plan, self.options, prototype),
            cameras=calibration.cameras,
            views=calibration.views,
            normalization=Normalization(
                np.asarray(mapping.body.normalization_center), mapping.body.normalization_scale
            ),
            source=source,
            image_encoding=self.options.image_encoding,
            overwrite=self.overwrite,
        ).open()

    def _write_session(
        self, writer: DatasetWriter, converter: SessionConverter, calibration: Calibration
    ) -> SyncReport:
        plan = converter.plan
        pose = self.plan.mapping.body.pose
        with writer.session(plan.info) as session:
            for frame in converter.frames(calibration, self.progress):
                self._append(session, frame, plan)
            report = converter.report()
            if session.frame_count == 0:
                raise _no_frames_error(str(plan.path), report, converter.frames_without_tags)
            metadata = {**plan.info.metadata, "sync": report.to_dict()}
            if pose.source == "tag" and pose.topic is None:
                metadata["frames_without_tags"] = converter.frames_without_tags
                metadata["on_missing_tags"] = pose.on_missing
            session.set_metadata(metadata)
        return report

    def _append(self, session: SessionWriter, frame: Frame, plan: SessionPlan) -> None:
        """Write one frame; a frame the writer refuses is named by its source and stamp, or skipped."""
        try:
            session.append(frame)
        except RecordError as error:
            if self.options.on_error == "skip":
                self.bad.append(BadMessage(str(plan.path), "frame", frame.time_ns, str(error)))
                return
            raise ConversionError(f"{plan.path}: frame at {frame.time_ns} ns was refused: {error}") from error

    def _echo_session(self, echo: Callable[[str], None], converter: SessionConverter, report: SyncReport) -> None:
        echo(f"{converter.plan.path}: session {converter.plan.info.id}")
        for line in report.lines():
            echo("  " + line)
        for stream in report.streams:
            if stream.messages and not stream.used:
                echo(
                    f"  warning: none of the {stream.messages} messages of {stream.stream} came within "
                    f"{report.tolerance_ms:g} ms of a frame; check its clock and the mapping's [sync.offsets_ms]"
                )
        if converter.views_without_color:
            echo(f"  {converter.views_without_color} depth images without their colour image were left out")
        if converter.non_finite_points:
            echo(f"  {converter.non_finite_points} non-finite cloud points (no return) were dropped")
        if converter.frames_without_tags:
            action = "dropped" if self.plan.mapping.body.pose.on_missing == "drop" else "kept with an invalid pose"
            echo(f"  {converter.frames_without_tags} frames without a tag in view were {action}")


def _prototype(
    plan: ConversionPlan, converter: SessionConverter, calibration: Calibration, points: int
) -> npt.NDArray[np.float32]:
    """The mapping's prototype PLY; a legacy folder has none, so its first cloud stands in."""
    path = plan.folder / plan.mapping.body.prototype
    if path.is_file():
        return np.asarray(read_ply(path, max_points=MAX_POINTS).points, dtype=np.float32)
    if plan.mapping.source.kind != "deepsoro":
        raise ConversionError(
            f"{path}: the body prototype named in the mapping is missing; give a PLY of the body's points"
        )
    for frame in converter.frames(calibration):
        for cloud in frame.clouds.values():
            cloud_points = np.asarray(cloud.points, dtype=np.float32)
            count = min(points, len(cloud_points))
            keep = np.sort(np.random.default_rng(0).choice(len(cloud_points), size=count, replace=False))
            return cloud_points[keep]
    raise ConversionError(f"{converter.where}: no frame with a cloud to make the body prototype from")


def _body(plan: ConversionPlan, options: ConvertOptions, prototype: npt.NDArray[np.float32]) -> Body:
    mapping = plan.mapping
    rest = read_ply(plan.folder / mapping.body.rest_shape, max_points=MAX_POINTS) if mapping.body.rest_shape else None
    return Body(
        name=options.body or mapping.body.name,
        size_mm=options.body_size_mm or mapping.body.size_mm,
        prototype=prototype,
        rest_shape=None if rest is None else np.asarray(rest.points, dtype=np.float32),
        rest_faces=None if rest is None or rest.faces is None else np.asarray(rest.faces, dtype=np.int32),
    )


def _no_frames_error(where: str, report: SyncReport, frames_without_tags: int) -> ConversionError:
    if frames_without_tags:
        return ConversionError(
            f"{where}: no tag of the mapping's layout was seen in any of {frames_without_tags} frames; check "
            "body.pose (family, size_mm, tag ids) and that the views' colour images show the tags large enough "
            "(a tag needs about 15 pixels across)"
        )
    others = [stream for stream in report.streams if stream.required and stream.stream != report.anchor]
    worst = min(others, key=lambda stream: stream.used, default=None)
    detail = "the anchor stream has no messages"
    if worst is not None:
        detail = f"stream {worst.stream!r} matched {worst.used} of {worst.messages} messages"
        if worst.closest_miss_ms is not None:
            detail += f", its nearest came {worst.closest_miss_ms:.3f} ms from an anchor"
    return ConversionError(
        f"{where}: no frame matched within {report.tolerance_ms:g} ms of {report.anchor!r} ({detail}); "
        "check the streams' clocks or raise --tolerance-ms"
    )
