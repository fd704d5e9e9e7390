"""The 1.0 -> 1.1 step of ``migrate``: every view with a ``visibility`` mask gains ``pixel_class``.

Everything in the file is copied as it is (so the content fingerprint is unchanged); where a view
stores the boolean mask, ``pixel_class`` is BODY where it is true and UNKNOWN where it is false (a
1.0 mask does not say whether a pixel that missed the body saw background or an occluder), and
BACKGROUND (0) in the frames where the view is absent. ``/@schema_version`` becomes 1.1.0.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np

from softprop_data.format.columns import deflate
from softprop_data.format.hdf5 import attribute_list
from softprop_data.format.safety import MAX_READ_BYTES
from softprop_data.format.writer import HDF5_LIBVER
from softprop_data.records.dataset import PixelClass

__all__ = ["TO_VERSION", "add_pixel_classes"]

TO_VERSION = "1.1.0"


def add_pixel_classes(source: Path, target: Path) -> None:
    """Write ``target``: ``source`` (a 1.0 file) with pixel classes made from its visibility masks.

    A mask that is not (F, Hd, Wd) bool beside an (F,) ``present`` is left alone; validating the result
    reports it.
    """
    shutil.copyfile(source, target)
    with h5py.File(target, "r+", libver=HDF5_LIBVER) as file:
        for session in attribute_list(file["sessions"].attrs["order"]):
            for view in attribute_list(file["cameras/external"].attrs["order"]):
                group = file[f"sessions/{session}/clouds/{view}"]
                if "visibility" in group and "pixel_class" not in group:
                    _add(group)
        file.attrs["schema_version"] = TO_VERSION


def _add(group: h5py.Group) -> None:
    visibility, flags = group["visibility"], group.get("present")
    if visibility.ndim != 3 or visibility.dtype != np.bool_ or flags is None or flags.shape != visibility.shape[:1]:
        return
    present = np.asarray(flags[()], dtype=np.bool_)
    level = int(visibility.compression_opts) if visibility.compression == "gzip" else 4
    frames, height, width = visibility.shape
    classes = group.create_dataset(
        "pixel_class", shape=visibility.shape, dtype=np.uint8, chunks=(1, height, width), **deflate(level)
    )
    step = max(1, MAX_READ_BYTES // 4 // max(1, height * width))
    for start in range(0, frames, step):
        stop = min(start + step, frames)
        values = np.where(np.asarray(visibility[start:stop]), PixelClass.BODY, PixelClass.UNKNOWN).astype(np.uint8)
        values[~present[start:stop]] = PixelClass.BACKGROUND
        for offset in np.flatnonzero(present[start:stop]).tolist():  # absent frames stay unwritten: the fill is 0
            classes[start + offset] = values[offset]
