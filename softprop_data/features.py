"""Cheap image features shared by the leakage report (``splits``) and the KNN baseline (``baselines``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset

__all__ = ["THUMBNAIL", "thumbnail_features"]

THUMBNAIL = 14  # the paper's KNN baseline compares 14x14 images


def thumbnail_features(dataset: SoftPropDataset, index: int) -> npt.NDArray[np.float32]:
    """Every camera's image of frame ``index`` at 14x14 (area averaging), flattened, in [0, 1].

    The paper's KNN space: the leakage report and the KNN baseline both compare frames in it.
    """
    import cv2

    small = [
        cv2.resize(image, (THUMBNAIL, THUMBNAIL), interpolation=cv2.INTER_AREA).reshape(-1)
        for image in dataset.images(index).values()
    ]
    return np.concatenate(small).astype(np.float32) / 255.0
