"""The files of a raw capture: images, depth images, camera-info JSON and clouds (PLY or PCD).

Each reader names the file and its stream in a ``BadFile`` error (which the raw reader skips under
``on_error="skip"``); images that declare more than ``MAX_PIXELS`` are refused before decoding.
Depth is a single-channel 16-bit PNG or TIFF (depth units, ``depth_scale_mm`` mm each) or a 32-bit
float TIFF in metres. A cloud's non-finite points (an organised PCD's pixels without a return)
are dropped and counted; a cloud left with no point is a bad file.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from softprop_data.capture.pcd import PcdData, parse_pcd
from softprop_data.capture.ply import PlyData, read_ply
from softprop_data.errors import ConversionError, SoftPropError
from softprop_data.format.imagecodec import MAX_PIXELS, declared_size, is_tiff
from softprop_data.records.messages import CameraInfo, CloudMessage, DepthMessage, EncodedImage

__all__ = [
    "MAX_FILE_BYTES",
    "BadFile",
    "CloudFile",
    "cloud_message",
    "depth_message",
    "read_camera_info",
    "read_cloud",
    "read_cloud_file",
    "read_depth",
    "read_image",
    "read_pcd",
]

MAX_FILE_BYTES = 256 * 2**20
"""256 MiB: the largest file of one message (an image, a depth image, a cloud) a raw capture may hold."""
MAX_CLOUD_POINTS = 10_000_000
MM_PER_M = 1000.0  # float depth is in metres (REP 118), whatever depth_scale_mm says of integer depth


class BadFile(ConversionError):
    """One message that cannot be read (skipped under on_error="skip"); the text names the file."""


def _bytes(path: Path, stream: str) -> bytes:
    """The file's bytes; a FIFO or device (which would never end) and a file over the limit are bad files."""
    try:
        status = os.stat(path)
        if not stat.S_ISREG(status.st_mode):
            raise BadFile(f"{path}: the file of stream {stream!r} is not a regular file (a folder, FIFO or device)")
        if status.st_size > MAX_FILE_BYTES:
            raise BadFile(
                f"{path}: the file of stream {stream!r} is {status.st_size} bytes, over the "
                f"{MAX_FILE_BYTES // 2**20} MiB limit of one message; replace it"
            )
        return path.read_bytes()
    except OSError as error:
        raise BadFile(f"{path}: cannot read the file of stream {stream!r} ({error.strerror}); restore it") from None


def _decode(data: bytes, flags: int, path: Path, stream: str, what: str) -> npt.NDArray[Any]:
    size = declared_size(data)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise BadFile(f"{path}: this {what} of stream {stream!r} declares {size[0]}x{size[1]} pixels; replace it")
    if size is None and is_tiff(data):
        raise BadFile(f"{path}: this TIFF {what} of stream {stream!r} declares no readable size; replace it")
    pixels = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags) if data else None
    if pixels is None:
        raise BadFile(f"{path}: OpenCV cannot decode this {what} of stream {stream!r}; it is corrupt, replace it")
    return np.asarray(pixels)


def read_image(path: Path, stream: str) -> npt.NDArray[np.uint8] | EncodedImage:
    data = _bytes(path, stream)
    if path.suffix.lower() in (".jpg", ".jpeg"):
        if not data.startswith(b"\xff\xd8") or not data.rstrip(b"\0").endswith(b"\xff\xd9"):
            raise BadFile(f"{path}: not a whole JPEG file (stream {stream!r}); it is cut or corrupt, replace it")
        _decode(data, cv2.IMREAD_REDUCED_COLOR_8, path, stream, "JPEG image")
        return EncodedImage(data, "jpeg")
    bgr = _decode(data, cv2.IMREAD_COLOR, path, stream, "image")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def read_depth(path: Path, stream: str) -> npt.NDArray[np.uint16] | npt.NDArray[np.float32]:
    """A 16-bit depth image (PNG or TIFF) as uint16, or a 32-bit float one (TIFF, metres) with non-finite as 0."""
    depth = _decode(_bytes(path, stream), cv2.IMREAD_UNCHANGED, path, stream, "depth image")
    if depth.ndim == 2 and depth.dtype == np.uint16:
        return depth.astype(np.uint16)
    if depth.ndim == 2 and depth.dtype == np.float32:
        metres = depth.astype(np.float32)
        metres[~np.isfinite(metres)] = 0.0  # NaN and inf mean no return, as 0 does
        return metres
    raise BadFile(
        f"{path}: depth of stream {stream!r} is {depth.dtype} with shape {depth.shape}, not a single-channel "
        "16-bit PNG or TIFF (depth units) or a 32-bit float TIFF (metres); write depth in one of those"
    )


def depth_message(stream: str, time_ns: int, frame_id: str, path: Path, depth_scale_mm: float) -> DepthMessage:
    """The depth image at ``path``: integer depth in ``depth_scale_mm`` mm per unit, float depth in metres."""
    depth = read_depth(path, stream)
    return DepthMessage(stream, time_ns, frame_id, depth, MM_PER_M if depth.dtype == np.float32 else depth_scale_mm)


def read_camera_info(path: Path, stream: str) -> CameraInfo:
    try:
        calibration = json.loads(_bytes(path, stream).decode("utf-8"))
        width, height = int(calibration["width"]), int(calibration["height"])
        if "intrinsic_matrix" in calibration:  # Open3D's PinholeCameraIntrinsic: K column by column
            intrinsics = np.asarray(calibration["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
            return CameraInfo(width, height, intrinsics, np.zeros(5), "none")
        intrinsics = np.asarray(calibration["intrinsics"], dtype=np.float64).reshape(3, 3)
        distortion = np.asarray(calibration.get("distortion", []), dtype=np.float64).reshape(-1)
        return CameraInfo(width, height, intrinsics, distortion, str(calibration.get("distortion_model", "plumb_bob")))
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError, RecursionError) as error:
        raise BadFile(
            f"{path}: not a camera info JSON of stream {stream!r} ({type(error).__name__}: {error}); it needs width, "
            "height and intrinsics (3x3 rows) or Open3D's intrinsic_matrix"
        ) from None


class CloudFile(NamedTuple):
    """A cloud file's finite points (the file's unit), their colours, and how many non-finite points were dropped."""

    points: npt.NDArray[np.float32]
    colors: npt.NDArray[np.uint8] | None
    non_finite: int


def read_cloud_file(path: Path, stream: str, *, pcd: bool | None = None) -> CloudFile:
    """The finite points of a PCD (``pcd``, by default a ``.pcd`` name) or PLY file; one without any is bad."""
    try:
        if path.suffix.lower() == ".pcd" if pcd is None else pcd:
            cloud: PcdData | PlyData = parse_pcd(_bytes(path, stream), path)
        else:
            cloud = read_ply(path, max_points=MAX_CLOUD_POINTS)
    except BadFile:
        raise
    except SoftPropError as error:
        raise BadFile(f"{error} (stream {stream!r})") from None
    finite = np.all(np.isfinite(cloud.points), axis=1)
    dropped = int(len(finite) - np.count_nonzero(finite))
    if dropped == len(finite):
        raise BadFile(
            f"{path}: the cloud of stream {stream!r} has no finite point ({dropped} non-finite dropped); "
            "replace it, or pass --on-error skip to leave it out"
        )
    colors = None if cloud.colors is None else cloud.colors[finite]
    return CloudFile(cloud.points[finite], colors, dropped)


def cloud_message(stream: str, time_ns: int, frame_id: str, path: Path, mm_per_unit: float) -> CloudMessage:
    """The cloud file at ``path`` as a message in mm, with the count of non-finite points dropped."""
    cloud = read_cloud_file(path, stream)
    points = cloud.points * np.float32(mm_per_unit)
    return CloudMessage(stream, time_ns, frame_id, points, cloud.colors, cloud.non_finite)


def read_cloud(path: Path, stream: str) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]:
    """The finite points and their colours of a ``.pcd`` or ``.ply`` file."""
    cloud = read_cloud_file(path, stream)
    return cloud.points, cloud.colors


def read_pcd(path: Path, stream: str) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]:
    """The finite points (in the file's unit) and colours of stream ``stream``'s PCD file, whatever its name."""
    cloud = read_cloud_file(path, stream, pcd=True)
    return cloud.points, cloud.colors
