"""Small format 1.1 datasets (truth and pixel classes) written through the real writer, for the tests."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from builders import SESSIONS, header, make_frames

from softprop_data.format import DatasetWriter, Frame
from softprop_data.records.dataset import PixelClass

__all__ = ["frames_1_1", "header_with_mesh", "write_1_1"]


def header_with_mesh() -> dict[str, Any]:
    given = header()
    rest = given["body"].rest_shape
    faces = np.arange(48, dtype=np.int32).reshape(16, 3)
    given["body"] = dataclasses.replace(given["body"], rest_faces=faces)
    assert rest is not None and len(rest) == 50
    return given


def frames_1_1(session_index: int, count: int, *, with_pose: bool, classes_only: bool = True) -> list[Frame]:
    """``make_frames`` plus truth, and pixel classes on kinect0 (derived from its visibility, which stays or goes)."""
    rest = header()["body"].rest_shape
    frames = []
    for index, frame in enumerate(make_frames(session_index, count, with_pose=with_pose)):
        clouds = dict(frame.clouds)
        first = clouds["kinect0"]
        assert first.visibility is not None
        classes = np.where(first.visibility, PixelClass.BODY, PixelClass.OCCLUDER).astype(np.uint8)
        classes[0, : index + 1] = PixelClass.BACKGROUND
        classes[-1, -1] = PixelClass.UNKNOWN
        clouds["kinect0"] = dataclasses.replace(
            first, pixel_class=classes, visibility=None if classes_only else first.visibility
        )
        truth = (rest + 0.5 * (index + 1) * (session_index + 1)).astype(np.float32)
        frames.append(dataclasses.replace(frame, clouds=clouds, truth=truth))
    return frames


def write_1_1(path: Path, *, classes_only: bool = True, with_truth: bool = True) -> dict[str, list[Frame]]:
    given = header_with_mesh()
    written = {}
    with DatasetWriter(path, **given) as writer:
        for index, (info, count) in enumerate(zip(SESSIONS, (4, 3), strict=True)):
            frames = frames_1_1(index, count, with_pose=index == 0, classes_only=classes_only)
            if not with_truth:
                frames = [dataclasses.replace(frame, truth=None) for frame in frames]
            written[info.id] = frames
            writer.write_session(info, frames)
    return written
