"""Cheap image features shared by the leakage report (``splits``) and the KNN and linear baselines (``baselines``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset

__all__ = ["THUMBNAIL", "camera_thumbnails", "thumbnail_features", "thumbnails_by_size"]

THUMBNAIL = 14  # the paper's KNN baseline compares 14x14 images


def camera_thumbnails(dataset: SoftPropDataset, index: int, size: int = THUMBNAIL) -> list[npt.NDArray[np.uint8]]:
    """Every camera's image of frame ``index`` area-averaged to ``size`` x ``size`` (size, size, 3), in camera order."""
    return thumbnails_by_size(dataset, index, (size,))[size]


def thumbnails_by_size(
    dataset: SoftPropDataset, index: int, sizes: tuple[int, ...]
) -> dict[int, list[npt.NDArray[np.uint8]]]:
    """:func:`camera_thumbnails` at each of ``sizes``, the frame's images decoded once."""
    import cv2

    images = list(dataset.images(index).values())
    return {
        size: [np.asarray(cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)) for image in images]
        for size in sizes
    }


def thumbnail_features(dataset: SoftPropDataset, index: int) -> npt.NDArray[np.float32]:
    """Every camera's image of frame ``index`` at 14x14 (area averaging), flattened, in [0, 1].

    The paper's KNN space: the leakage report and the KNN baseline both compare frames in it.
    """
    small = [thumbnail.reshape(-1) for thumbnail in camera_thumbnails(dataset, index)]
    return np.concatenate(small).astype(np.float32) / 255.0
