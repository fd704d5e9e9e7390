"""JPEG and PNG encoding of RGB images (OpenCV works in BGR; the format stores RGB)."""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["decode_image", "encode_image"]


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


def decode_image(data: bytes) -> npt.NDArray[np.uint8] | None:
    """The RGB pixels of JPEG or PNG bytes, or None where they do not decode."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return None
    return np.ascontiguousarray(bgr[..., ::-1])
