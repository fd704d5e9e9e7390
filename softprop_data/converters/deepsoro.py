"""Legacy DeepSoRo folders: numbered NumPy camera stacks and Kinect clouds and poses, in metres.

::

    <folder>/in/{i}.npy              (H, W, 3C) or (3C, H, W), uint8 or float: C internal cameras' RGB, stacked
    <folder>/ex/{i}_downsample.pcd   the Kinect's cloud of frame i, metres, in the Kinect frame
    <folder>/ex/pose_{i}.npy         4x4 T_kinect_body of frame i (the tracked AprilTags), metres

Frames are numbered ``0 .. N-1`` and read in numeric order (``10`` after ``9``). The files carry no
stamps: frame ``i`` is at ``i * period_s``. Nor do they carry calibration or a mapping file;
``default_mapping`` says what a converter needs, and intrinsics may be given to the reader.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.capture.mapping import (
    BodyMapping,
    BodyPoseMapping,
    CameraMapping,
    CaptureMapping,
    SessionMapping,
    SourceMapping,
    StreamMapping,
    ViewMapping,
    default_sync,
)
from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo, sha256_of_paths
from softprop_data.converters.raw_files import read_pcd
from softprop_data.errors import ConversionError
from softprop_data.records.dataset import Registration
from softprop_data.records.messages import (
    CameraInfo,
    CameraInfoMessage,
    CloudMessage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamKind,
)

__all__ = ["DEFAULT_PERIOD_S", "DeepSoRoReader", "default_mapping", "is_deepsoro_folder", "nominal_intrinsics"]

DEFAULT_PERIOD_S = 1 / 30
_MM_PER_M = 1000.0
_PARTS = {  # what each frame needs: its file name pattern below the folder
    "images": ("in", re.compile(r"(\d+)\.npy"), "in/{}.npy"),
    "cloud": ("ex", re.compile(r"(\d+)_downsample\.pcd"), "ex/{}_downsample.pcd"),
    "pose": ("ex", re.compile(r"pose_(\d+)\.npy"), "ex/pose_{}.npy"),
}


def is_deepsoro_folder(path: Path) -> bool:
    """A legacy DeepSoRo folder: ``in/`` and ``ex/`` side by side."""
    return path.is_dir() and (path / "in").is_dir() and (path / "ex").is_dir()


@dataclass(frozen=True)
class _Stream:
    name: str
    kind: StreamKind
    part: str  # "images", "cloud", "pose" or "info"
    owner: str  # the camera or view


def _streams(cameras: int, view: str, infos: Collection[str]) -> list[_Stream]:
    streams = [_Stream(f"{name}/camera_info", "camera_info", "info", name) for name in infos]
    streams += [_Stream(f"cam{number}/image", "image", "images", f"cam{number}") for number in range(cameras)]
    return [*streams, _Stream(f"{view}/cloud", "cloud", "cloud", view), _Stream(f"{view}/pose", "pose", "pose", view)]


class DeepSoRoReader(SourceReader):
    """A legacy DeepSoRo folder (``in/``, ``ex/``).

    Streams: ``cam0/image`` .. ``cam{C-1}/image``, ``<view>/cloud`` and ``<view>/pose`` (mm), plus
    ``<name>/camera_info`` at time 0 for each camera or view ``intrinsics`` names. Float images in
    [0, 1] are scaled by 255; other floats are taken as 0..255.
    """

    kind = "deepsoro"

    def __init__(
        self,
        path: Path,
        options: ReaderOptions | None = None,
        *,
        period_s: float = DEFAULT_PERIOD_S,
        cameras: int = 5,
        view: str = "kinect0",
        intrinsics: Mapping[str, CameraInfo] | None = None,
    ) -> None:
        super().__init__(path, options)
        if period_s <= 0 or cameras < 1:
            raise ConversionError(f"{self.path}: period_s must be positive and cameras at least 1")
        self.period_s, self.cameras, self.view = period_s, cameras, view
        self.intrinsics = dict(intrinsics or {})
        owners = {f"cam{number}" for number in range(cameras)} | {view}
        unknown = sorted(set(self.intrinsics) - owners)
        if unknown:
            raise ConversionError(
                f"{self.path}: intrinsics for {', '.join(unknown)}, which this folder lacks; "
                f"name them {', '.join(sorted(owners))}"
            )
        self._all = _streams(cameras, view, self.intrinsics)
        self._files: dict[str, dict[int, Path]] | None = None
        self._told = False

    def _time(self, index: int) -> int:
        return round(index * self.period_s * 1e9)

    def _scan(self) -> dict[str, dict[int, Path]]:
        """Part -> frame index -> file, from the folder listing (nothing is loaded)."""
        if self._files is None:
            files: dict[str, dict[int, Path]] = {part: {} for part in _PARTS}
            for part, (folder, pattern, _) in _PARTS.items():
                if not (self.path / folder).is_dir():
                    raise ConversionError(
                        f"{self.path}: no {folder}/ folder; a DeepSoRo folder holds in/{{i}}.npy and "
                        "ex/{i}_downsample.pcd, ex/pose_{i}.npy; check the path"
                    )
                for file in sorted((self.path / folder).iterdir()):
                    match = pattern.fullmatch(file.name)
                    if match is not None:
                        files[part].setdefault(int(match.group(1)), file)
            if not files["images"]:
                raise ConversionError(f"{self.path}: no in/{{i}}.npy frames; check the path")
            self._files = files
        return self._files

    def _frames(self, *, report: bool) -> list[int]:
        """The complete frame indices; gaps and unpaired files fail, or are reported under on_error="skip"."""
        files = self._scan()
        count = 1 + max(max(found, default=-1) for found in files.values())
        gaps = [index for index in range(count) if any(index not in found for found in files.values())]
        gap_set = set(gaps)
        if gaps and self.options.on_error == "fail":
            listed = "; ".join(f"{index} (no {', '.join(self._absent(index))})" for index in gaps[:5])
            raise ConversionError(
                f"{self.path}: {len(gaps)} of frames 0..{count - 1} lack files, first {listed}; restore them, "
                "renumber the frames without gaps, or convert with on_error='skip' to leave them out"
            )
        told = self.options.report
        if report and told is not None and not self._told:
            self._told = True  # once per reader, however often the messages are read
            for index in gaps:
                reason = f"{self.path}: frame {index} has no {', '.join(self._absent(index))}; left out"
                told(BadMessage(str(self.path), "", self._time(index), reason))
        return [index for index in range(count) if index not in gap_set]

    def _absent(self, index: int) -> list[str]:
        return [name.format(index) for part, (_, _, name) in _PARTS.items() if index not in self._scan()[part]]

    def topics(self) -> list[TopicInfo]:
        """Every stream; camera info only where intrinsics were given."""
        frames = self._frames(report=False)
        first, last = self._time(frames[0]) if frames else None, self._time(frames[-1]) if frames else None
        return [
            TopicInfo(stream.name, stream.kind, 1, 0, 0)
            if stream.part == "info"
            else TopicInfo(stream.name, stream.kind, len(frames), first, last)
            for stream in self._all
        ]

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        """Per frame, in index order: the camera images, then the cloud and the pose (calibration first)."""
        names = [stream.name for stream in self._all]
        hint = " (camera info needs the reader's intrinsics)"
        self.check_known(topics, names, noun="stream", where="the DeepSoRo folder", none="", hint=hint)
        wanted = [stream for stream in self._all if stream.name in topics]
        return self._messages(wanted, self._frames(report=True))

    def _messages(self, wanted: list[_Stream], frames: list[int]) -> Iterator[Message]:
        for stream in wanted:
            if stream.part == "info":
                yield CameraInfoMessage(stream.name, 0, stream.owner, self.intrinsics[stream.owner])
        parts = {stream.part for stream in wanted}
        for index in frames:
            time_ns = self._time(index)
            try:
                images = self._images(index) if "images" in parts else []
                cloud = self._cloud(index) if "cloud" in parts else None
                pose = self._pose(index) if "pose" in parts else None
            except ConversionError as error:
                if self.options.on_error == "fail":
                    raise
                if self.options.report is not None:
                    self.options.report(BadMessage(str(self.path), "", time_ns, str(error)))
                continue
            for stream in wanted:
                if stream.part == "images":
                    yield ImageMessage(stream.name, time_ns, stream.owner, images[int(stream.owner[3:])])
                elif stream.part == "cloud" and cloud is not None:
                    yield CloudMessage(stream.name, time_ns, self.view, cloud[0], cloud[1])
                elif stream.part == "pose" and pose is not None:
                    yield PoseMessage(stream.name, time_ns, self.view, "body", pose)

    def _load(self, path: Path) -> npt.NDArray[Any]:
        try:
            return np.asarray(np.load(path, allow_pickle=False))
        except (OSError, ValueError, EOFError) as error:
            raise ConversionError(
                f"{path}: cannot load this NumPy file ({error}); save it again with np.save"
            ) from None

    def _images(self, index: int) -> list[npt.NDArray[np.uint8]]:
        path = self._scan()["images"][index]
        return _split_cameras(self._load(path), self.cameras, path)

    def _cloud(self, index: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]:
        points, colors = read_pcd(self._scan()["cloud"][index], f"{self.view}/cloud")
        return points * np.float32(_MM_PER_M), colors

    def _pose(self, index: int) -> npt.NDArray[np.float64]:
        path = self._scan()["pose"][index]
        matrix = self._load(path)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ConversionError(f"{path}: a pose must be a finite 4x4 matrix, not shape {matrix.shape}; fix it")
        pose = matrix.astype(np.float64)
        pose[:3, 3] *= _MM_PER_M
        return pose


def _split_cameras(stack: npt.NDArray[Any], cameras: int, path: Path) -> list[npt.NDArray[np.uint8]]:
    channels = 3 * cameras
    if stack.ndim == 3 and stack.shape[-1] == channels:
        pixels = stack
    elif stack.ndim == 3 and stack.shape[0] == channels:
        pixels = np.moveaxis(stack, 0, -1)
    else:
        raise ConversionError(
            f"{path}: shape {stack.shape} is not (H, W, {channels}) or ({channels}, H, W) for {cameras} cameras; "
            "pass the reader the folder's camera count"
        )
    if np.issubdtype(pixels.dtype, np.floating):
        if not np.all(np.isfinite(pixels)):
            raise ConversionError(f"{path}: the images hold NaN or infinite values; fix the file")
        scale = 255.0 if pixels.size and float(pixels.max()) <= 1.0 else 1.0
        pixels = np.round(np.clip(pixels * scale, 0, 255))
    elif pixels.dtype != np.uint8:
        pixels = np.clip(pixels, 0, 255)
    rgb = pixels.astype(np.uint8)
    return [np.ascontiguousarray(rgb[..., 3 * number : 3 * number + 3]) for number in range(cameras)]


def _stream_mapping(stream: _Stream, view: str, rate_hz: float) -> StreamMapping:
    if stream.part == "pose":
        return StreamMapping(stream.name, stream.name, "pose", "pose", "body_pose", view, rate_hz, view, "body")
    role = f"external:{view}" if stream.owner == view else f"internal:{stream.owner}"
    rate = 0.0 if stream.part == "info" else rate_hz
    return StreamMapping(stream.name, stream.name, stream.kind, stream.kind, role, stream.owner, rate)


def default_mapping(
    folder: Path,
    *,
    cameras: int = 5,
    view: str = "kinect0",
    body: str = "baymax",
    body_size_mm: float = 400.0,
    prototype: str = "body_prototype.ply",
    normalization_center: Sequence[float] = (0.0, 0.0, 0.0),
    normalization_scale_mm: float = 200.0,
    period_s: float = DEFAULT_PERIOD_S,
    session: str = "s01",
    deformation: Literal["free", "compliant"] = "free",
    sha256: str | None = None,
) -> CaptureMapping:
    """What a converter needs to know of a legacy DeepSoRo folder, which carries no mapping file.

    The folder holds no calibration, so every ``T_body_camera`` and the view's ``T_world_view`` are the
    identity (the world frame is the Kinect's); replace them (``dataclasses.replace``) where the
    rig's calibration is known. The body pose is the tracked ``<view>/pose`` (T_kinect_body) of every
    frame. The view has no depth stream (``depth`` is ``""``), only ``cloud``. Camera-info topics are
    ``<name>/camera_info``: give the reader ``intrinsics`` for every camera and the view.
    ``source.kind`` is ``"deepsoro"``, which this in-memory mapping may hold although a mapping file
    may not, and ``length_unit`` is ``"m"``.
    """
    identity = np.eye(4)
    camera_names = [f"cam{number}" for number in range(cameras)]
    rate = 1.0 / period_s
    streams = tuple(_stream_mapping(stream, view, rate) for stream in _streams(cameras, view, [*camera_names, view]))
    mapped_cameras = tuple(
        CameraMapping(name, f"{name}/image", f"{name}/camera_info", identity, frame_id=name) for name in camera_names
    )
    return CaptureMapping(
        source=SourceMapping(
            kind="deepsoro",
            sha256=sha256 if sha256 is not None else sha256_of_paths([folder]),
            length_unit="m",
            generator="DeepSoRo legacy folder (in/, ex/)",
        ),
        body=BodyMapping(
            body,
            body_size_mm,
            prototype,
            np.asarray(normalization_center, dtype=np.float64).reshape(3),
            normalization_scale_mm,
            BodyPoseMapping("static", T_world_body=identity, topic=f"{view}/pose"),
        ),
        cameras=mapped_cameras,
        views=(
            ViewMapping(
                view,
                depth="",
                camera_info=f"{view}/camera_info",
                T_world_view=identity,
                registration=Registration("identity"),
                cloud=f"{view}/cloud",
                frame_id=view,
            ),
        ),
        sessions=(SessionMapping(session, Path(folder).name, deformation),),
        sync=default_sync(mapped_cameras, streams),
        streams=streams,
    )


def nominal_intrinsics(folder: Path, mapping: CaptureMapping) -> dict[str, CameraInfo]:
    """Legacy folders carry no calibration: nominal pinholes (90 degrees inside, Kinect v1 outside)."""
    first = next(iter(sorted((folder / "in").glob("*.npy"))), None)
    if first is None:
        raise ConversionError(f"{folder}/in: no .npy images; a legacy DeepSoRo folder holds in/0.npy, in/1.npy, ...")
    shape = np.load(first, mmap_mode="r", allow_pickle=False).shape
    height, width = (shape[1], shape[2]) if len(shape) == 3 and shape[0] == 15 else (shape[0], shape[1])
    focal = width / 2.0  # tan(45 degrees) = 1
    inside = np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    kinect = np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])
    infos = {camera.name: CameraInfo(int(width), int(height), inside) for camera in mapping.cameras}
    infos.update({view.name: CameraInfo(640, 480, kinect) for view in mapping.views})
    return infos
