"""JPEG and PNG encoding of RGB images (OpenCV works in BGR; the format stores RGB).

Decoding reads the size the header declares first (PNG, JPEG or TIFF) and refuses images over
``MAX_PIXELS``: a few kilobytes of PNG or TIFF can declare gigapixels, which OpenCV would allocate
before finding the data short. A TIFF whose size cannot be read is not decoded at all.
"""

from __future__ import annotations

import struct
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["MAX_PIXELS", "declared_size", "decode_image", "encode_image", "is_tiff"]

MAX_PIXELS = 64_000_000  # 8000 x 8000: far beyond any internal camera or Kinect
_TIFF_MAGICS = (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")
_TIFF_INTEGERS = {3: "H", 4: "I", 16: "Q"}  # SHORT, LONG, LONG8: the types a TIFF size is written in
_JPEG_FRAME_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def encode_image(rgb: npt.NDArray[np.uint8], encoding: Literal["jpeg", "png"], quality: int = 95) -> bytes:
    import cv2

    bgr = np.ascontiguousarray(rgb[..., ::-1])
    if encoding == "jpeg":
        ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, buffer = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {rgb.shape} image as {encoding}")
    return bytes(buffer.tobytes())


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR, a TIFF's first directory or a JPEG's frame header, or None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if is_tiff(data):
        return _tiff_size(data)
    if data[:2] != b"\xff\xd8":
        return None
    position = 2
    while position + 9 <= len(data) and data[position] == 0xFF:
        marker, length = data[position + 1], int.from_bytes(data[position + 2 : position + 4], "big")
        if marker in _JPEG_FRAME_MARKERS:
            height = int.from_bytes(data[position + 5 : position + 7], "big")
            return int.from_bytes(data[position + 7 : position + 9], "big"), height
        position += 2 + length
    return None


def is_tiff(data: bytes) -> bool:
    """A TIFF or BigTIFF file, either byte order (16-bit and float depth images are written as TIFF)."""
    return data[:4] in _TIFF_MAGICS


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    """ImageWidth (tag 256) and ImageLength (257) of the first image directory, where both are in ``data``."""
    order = "<" if data[:2] == b"II" else ">"
    big = data[2:4] in (b"+\0", b"\0+")
    count_format, entry_size, value_size = (f"{order}Q", 20, 8) if big else (f"{order}H", 12, 4)
    try:
        directory = struct.unpack_from(f"{order}Q" if big else f"{order}I", data, 8 if big else 4)[0]
        (entries,) = struct.unpack_from(count_format, data, directory)
        start = directory + struct.calcsize(count_format)
        found = {}
        for entry in range(min(int(entries), 4096)):
            tag, kind = struct.unpack_from(f"{order}HH", data, start + entry * entry_size)
            if tag in (256, 257) and kind in _TIFF_INTEGERS:
                value_at = start + entry * entry_size + entry_size - value_size
                found[tag] = struct.unpack_from(order + _TIFF_INTEGERS[kind], data, value_at)[0]
    except struct.error:
        return None
    return (int(found[256]), int(found[257])) if {256, 257} <= found.keys() else None


def decode_image(data: bytes) -> npt.NDArray[np.uint8] | None:
    """The RGB pixels of JPEG, PNG or TIFF bytes, or None where they do not decode or declare over ``MAX_PIXELS``."""
    import cv2

    size = declared_size(data)
    if (size is None and is_tiff(data)) or (size is not None and size[0] * size[1] > MAX_PIXELS):
        return None

    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return None
    return np.ascontiguousarray(bgr[..., ::-1])
