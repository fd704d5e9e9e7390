"""An entry's viewer frames as stored and published: downsampled clouds, int16 coordinates and uint16 distances.

An entry's ``viewer`` (entry format 1.2.0) holds up to four scored test frames: its three worst and its
median by per-frame ``hausdorff_mm``. Each frame keeps the ground truth and the prediction as the
scoring placed them (body frame, mm), each downsampled to at most ``MAX_POINTS`` points, and each
point's distance in mm to the other cloud (the whole cloud, before downsampling). A cloud is stored as::

    {"count": N, "origin": [x, y, z], "step": s, "xyz": base64(int16 little-endian, N x 3),
     "distance_step": t, "distance": base64(uint16 little-endian, N)}

so that point i is ``origin + s * xyz[i]`` and its distance ``t * distance[i]``: 8 bytes a point, under
11 in base64. The whole viewer, as the compact JSON that ``render`` writes to its ``viewers/*.js`` file,
is at most ``VIEWER_BUDGET`` bytes (200 kB); ``check_viewer`` refuses one that is not, or whose arrays
do not decode to ``count`` finite points.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.leaderboard.errors import EntryError

__all__ = [
    "MAX_POINTS",
    "SITE_BUDGET",
    "VIEWER_BUDGET",
    "VIEWER_FRAMES",
    "check_viewer",
    "decode_cloud",
    "encode_cloud",
    "viewer_json",
    "viewer_summary",
]

MAX_POINTS = 1500
"""Points per downsampled cloud at most: 4 frames x 2 clouds x 1,500 points x 10.7 base64 bytes = 128 kB."""
VIEWER_BUDGET = 200_000
"""Bytes of one entry's viewer data (its ``viewers/*.js`` file) at most."""
SITE_BUDGET = 20_000_000
"""Bytes of the whole published ``leaderboard/`` folder at most (docs/leaderboard.md)."""
VIEWER_FRAMES = 4
"""The three worst test frames and the median one."""
_WRAPPER_BYTES = 512  # the line of script around the JSON in a viewers/*.js file, at most
_INT16 = 32767
_UINT16 = 65535
_REMEDY = "submit the entry again with this softprop-data (leaderboard submit) to store its frames anew"


def _encode(values: npt.NDArray[Any]) -> str:
    return base64.b64encode(np.ascontiguousarray(values).tobytes()).decode("ascii")


def encode_cloud(points: npt.ArrayLike, distances: npt.ArrayLike, seed: int, where: str) -> dict[str, Any]:
    """A cloud's stored form: at most ``MAX_POINTS`` of its points (a seeded draw, kept in order), quantised.

    ``distances`` are each point's distance in mm to the other (whole) cloud; ``where`` names the cloud (frame id
    and side) in a refusal. Refuses empty or non-finite input.
    """
    cloud = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    spread = np.asarray(distances, dtype=np.float64).reshape(-1)
    if len(cloud) == 0 or len(cloud) != len(spread):
        raise EntryError(
            f"{where}: a viewer cloud needs at least one point and one distance per point, got {len(cloud)} points "
            f"and {len(spread)} distances; check the frame's cloud in the submission and the dataset"
        )
    if not (np.isfinite(cloud).all() and np.isfinite(spread).all()):
        raise EntryError(
            f"{where}: the viewer cloud has non-finite points or distances; "
            "score the submission to see the frame's values, and submit finite points"
        )
    if len(cloud) > MAX_POINTS:
        keep = np.sort(np.random.default_rng(seed).choice(len(cloud), MAX_POINTS, replace=False))
        cloud, spread = cloud[keep], spread[keep]
    low, high = cloud.min(axis=0), cloud.max(axis=0)
    origin = (low + high) / 2.0
    step = max(float(np.max(high - low)) / (2.0 * _INT16), 1e-6)
    quantised = np.clip(np.rint((cloud - origin) / step), -_INT16, _INT16).astype("<i2")
    distance_step = max(float(spread.max()) / _UINT16, 1e-6)
    distance = np.clip(np.rint(spread / distance_step), 0, _UINT16).astype("<u2")
    return {
        "count": len(cloud),
        "origin": [float(value) for value in origin],
        "step": step,
        "xyz": _encode(quantised),
        "distance_step": distance_step,
        "distance": _encode(distance),
    }


def _decode(text: str, dtype: str, count: int, what: str) -> npt.NDArray[Any]:
    try:
        raw = base64.b64decode(text.encode("ascii"), validate=True)
    except (binascii.Error, ValueError, UnicodeEncodeError):
        raise EntryError(f"{what} is not base64") from None
    values = np.frombuffer(raw, dtype=dtype)
    if len(values) != count:
        raise EntryError(f"{what} holds {len(values)} values, not {count}")
    return values


def decode_cloud(cloud: Mapping[str, Any], what: str = "the cloud") -> tuple[npt.NDArray[np.float64], npt.NDArray[Any]]:
    """(points (N, 3) mm, distances (N,) mm) of a stored cloud; ``EntryError`` naming ``what`` if it is broken."""
    count = int(cloud["count"])
    if not 1 <= count <= MAX_POINTS:
        raise EntryError(f"{what} has {count} points, not 1 to {MAX_POINTS}")
    numbers = [*cloud["origin"], cloud["step"], cloud["distance_step"]]
    if not all(isinstance(value, (int, float)) and np.isfinite(value) for value in numbers):
        raise EntryError(f"{what}: origin, step or distance_step is not a finite number")
    xyz = _decode(cloud["xyz"], "<i2", 3 * count, f"{what}: xyz").reshape(count, 3)
    distance = _decode(cloud["distance"], "<u2", count, f"{what}: distance")
    points = np.asarray(cloud["origin"], np.float64) + float(cloud["step"]) * xyz.astype(np.float64)
    return points, float(cloud["distance_step"]) * distance.astype(np.float64)


def viewer_json(viewer: Mapping[str, Any]) -> str:
    """The viewer's compact JSON, as the page's data file holds it."""
    return json.dumps(viewer, separators=(",", ":"), sort_keys=True, allow_nan=False)


def viewer_summary(viewer: Mapping[str, Any]) -> dict[str, Any]:
    """The viewer without its clouds (a few hundred bytes, not 130 kB): what ``leaderboard submit --json`` prints.

    Per frame its pick, uid, session, view and Hausdorff, and per side (truth, prediction) the points before
    downsampling (``points``) and as stored (``stored_points``); then the stored viewer JSON's bytes and sha256.
    """
    text = viewer_json(viewer).encode("utf-8")
    frames = [
        {
            **{name: frame[name] for name in ("pick", "frame_uid", "session_id", "view", "hausdorff_mm", "points")},
            "stored_points": {side: frame[side]["count"] for side in ("truth", "prediction")},
        }
        for frame in viewer["frames"]
    ]
    return {
        "metric": viewer.get("metric"),
        "frames": frames,
        "clouds": "left out: the store and render's viewers/*.js hold them",
        "bytes": len(text),
        "sha256": hashlib.sha256(text).hexdigest(),
    }


def check_viewer(viewer: Mapping[str, Any], where: str, remedy: str = _REMEDY) -> None:
    """Refuse (``EntryError`` naming ``where``) a schema-valid viewer whose arrays are broken or that is too big."""
    for position, frame in enumerate(viewer["frames"]):
        for name in ("truth", "prediction"):
            try:
                decode_cloud(frame[name], f"field viewer.frames[{position}].{name}")
            except EntryError as error:
                raise EntryError(f"{where}: {error}; {remedy}") from None
        if not np.isfinite(frame["hausdorff_mm"]):
            raise EntryError(f"{where}: field viewer.frames[{position}].hausdorff_mm is not finite; {remedy}")
    size = len(viewer_json(viewer).encode("utf-8")) + _WRAPPER_BYTES
    if size > VIEWER_BUDGET:
        raise EntryError(
            f"{where}: its viewer data takes {size:,} bytes, over the budget of {VIEWER_BUDGET:,} per entry; {remedy}"
        )
