"""The rest baseline: the undeformed body, whole, as one whole-body prediction (``/views/all``).

The rest surface (``/body/rest_shape`` with ``/body/rest_faces``) is sampled by area at
``REST_SAMPLES`` points with a fixed seed (without faces: the rest vertices, or else the
prototype), in the body frame, and submitted for every frame as ``/views/all``. ``score`` places it
in each view by the frame's pose and rates it by the visible protocol, which keeps the band at the
silhouette that a cut made per view would lose. It fits nothing and reads no cloud: only the body
and, to refuse frames a whole-body prediction cannot be placed in, the poses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from softprop_data.baselines.errors import BaselineError
from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics.oracle import sample_surface

__all__ = ["REST_SAMPLES", "REST_SEED", "check_poses", "rest_shape"]

REST_SAMPLES = 10_000
REST_SEED = 0


def rest_shape(dataset: SoftPropDataset) -> npt.NDArray[np.float32]:
    """The rest surface sampled by area (or the rest vertices, or the prototype, where there is no mesh), mm."""
    body = dataset.body
    if body.rest_shape is not None and body.rest_faces is not None and len(body.rest_faces):
        return sample_surface(body.rest_shape, body.rest_faces, REST_SAMPLES, REST_SEED).astype(np.float32)
    shape = body.rest_shape if body.rest_shape is not None else body.prototype
    return np.asarray(shape, dtype=np.float32)


def check_poses(dataset: SoftPropDataset, indices: Sequence[int], method: str = "rest") -> None:
    """Refuse frames of ``indices`` whose session records poses but whose pose is invalid: nothing places them
    (``method``: the whole-body baseline, named in the refusal)."""
    valid: dict[str, npt.NDArray[np.bool_] | None] = {}
    invalid: list[str] = []
    for index in indices:
        ref = dataset.frame_ref(index)
        if ref.session not in valid:
            found = dataset.session_poses(ref.session)
            valid[ref.session] = None if found is None else np.asarray(found[1], dtype=bool)
        flags = valid[ref.session]
        if flags is not None and not flags[ref.local_index]:
            invalid.append(f"{ref.uid} (/sessions/{ref.session}/pose/valid)")
    if invalid:
        raise BaselineError(
            f"{dataset.path}: {len(invalid)} frame(s) to predict have no valid pose (first: {invalid[0]}); the "
            f"{method} baseline is a whole-body prediction that score places by the pose, so split without those frames"
        )
