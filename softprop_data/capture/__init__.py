"""Capture-side records: the timestamped messages every source yields, before synchronisation."""

from __future__ import annotations

from softprop_data.capture.records import (
    CameraInfo,
    CameraInfoMessage,
    CaptureHeader,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamKind,
    StreamSpec,
)

__all__ = [
    "CameraInfo",
    "CameraInfoMessage",
    "CaptureHeader",
    "CloudMessage",
    "DepthMessage",
    "EncodedImage",
    "ImageMessage",
    "Message",
    "PoseMessage",
    "StreamKind",
    "StreamSpec",
]
