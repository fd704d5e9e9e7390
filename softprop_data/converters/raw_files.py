"""The files of a raw capture: images, 16-bit depth PNGs, camera-info JSON and clouds (PLY or PCD).

Each reader names the file and its stream in a ``BadFile`` error (which the raw reader skips under
``on_error="skip"``); images that declare more than ``MAX_PIXELS`` are refused before decoding.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from softprop_data._open3d import open3d
from softprop_data.capture.ply import read_ply
from softprop_data.errors import ConversionError, SoftPropError
from softprop_data.format.imagecodec import MAX_PIXELS, declared_size
from softprop_data.records.messages import CameraInfo, EncodedImage

__all__ = ["BadFile", "read_camera_info", "read_cloud", "read_depth", "read_image", "read_pcd"]


class BadFile(ConversionError):
    """One message that cannot be read (skipped under on_error="skip"); the text names the file."""


def _bytes(path: Path, stream: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as error:
        raise BadFile(f"{path}: cannot read the file of stream {stream!r} ({error.strerror}); restore it") from None


def _decode(data: bytes, flags: int, path: Path, stream: str, what: str) -> npt.NDArray[Any]:
    size = declared_size(data)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise BadFile(f"{path}: this {what} of stream {stream!r} declares {size[0]}x{size[1]} pixels; replace it")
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


def read_depth(path: Path, stream: str) -> npt.NDArray[np.uint16]:
    depth = _decode(_bytes(path, stream), cv2.IMREAD_UNCHANGED, path, stream, "depth image")
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise BadFile(
            f"{path}: depth of stream {stream!r} is {depth.dtype} with shape {depth.shape}, not a 16-bit "
            "single-channel PNG; write depth in uint16 units with depth_scale_mm"
        )
    return depth.astype(np.uint16)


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
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise BadFile(
            f"{path}: not a camera info JSON of stream {stream!r} ({type(error).__name__}: {error}); it needs width, "
            "height and intrinsics (3x3 rows) or Open3D's intrinsic_matrix"
        ) from None


def read_cloud(path: Path, stream: str) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]:
    if path.suffix.lower() == ".pcd":
        return read_pcd(path, stream)
    try:
        ply = read_ply(path)
    except SoftPropError as error:
        raise BadFile(f"{error} (stream {stream!r})") from None
    return ply.points, ply.colors


def read_pcd(path: Path, stream: str) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]:
    """Points (in the file's unit) and colours of stream ``stream``'s PCD file, read with open3d."""
    if not path.is_file():
        raise BadFile(f"{path}: no such PCD file (stream {stream!r}); restore it")
    cloud = open3d().io.read_point_cloud(str(path), format="pcd")
    points = np.asarray(cloud.points, dtype=np.float32).reshape(-1, 3)
    if len(points) == 0 and path.stat().st_size > 0:
        raise BadFile(f"{path}: open3d read no points from this PCD file (stream {stream!r}); check or replace it")
    colors = np.round(np.asarray(cloud.colors) * 255).astype(np.uint8) if cloud.has_colors() else None
    return points, colors
