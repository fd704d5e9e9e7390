"""The dataset fingerprint: one sha256 over every frame uid, image and cloud, in file order.

Framing (so that no two different datasets hash the same bytes)::

    H = sha256(b"softprop-fingerprint/1\\n")
    put(tag, payload) = H.update(tag + b"\\0" + len(payload).to_bytes(8, "little") + payload)
    for each session in /sessions@order, for each frame in order:
        put(b"uid", uid)
        for each camera in /cameras/internal@order:
            put(b"camera", name); put(b"encoding", "raw" | "jpeg" | "png")
            raw: put(b"shape", "H,W,3"); put(b"data", the uint8 pixels, C order)
            encoded: put(b"data", the stored bytes)
        for each view in /cameras/external@order:
            put(b"view", name)
            present: put(b"points", the float32 little-endian xyz, C order); absent: put(b"absent", b"")
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence

import h5py
import numpy as np
import numpy.typing as npt

__all__ = ["FingerprintHasher", "StoredImage", "fingerprint_of_file"]

_PREFIX = b"softprop-fingerprint/1\n"

StoredImage = tuple[str, "npt.NDArray[np.uint8] | bytes"]
"""An image as stored: (encoding, pixels) for raw, (encoding, bytes) for jpeg and png."""


class FingerprintHasher:
    """Accumulates frames in file order; ``hexdigest()`` is the dataset fingerprint."""

    def __init__(self) -> None:
        self._hash = hashlib.sha256(_PREFIX)

    def _put(self, tag: bytes, payload: bytes | memoryview) -> None:
        self._hash.update(tag + b"\0" + len(payload).to_bytes(8, "little"))
        self._hash.update(payload)

    def add_frame(
        self,
        uid: str,
        images: Sequence[tuple[str, StoredImage]],
        clouds: Sequence[tuple[str, npt.NDArray[np.float32] | None]],
    ) -> None:
        self._put(b"uid", uid.encode("utf-8"))
        for camera, (encoding, payload) in images:
            self._put(b"camera", camera.encode("utf-8"))
            self._put(b"encoding", encoding.encode("ascii"))
            if isinstance(payload, np.ndarray):
                self._put(b"shape", ",".join(map(str, payload.shape)).encode("ascii"))
                self._put(b"data", np.ascontiguousarray(payload, dtype=np.uint8).tobytes())
            else:
                self._put(b"data", payload)
        for view, points in clouds:
            self._put(b"view", view.encode("utf-8"))
            if points is None:
                self._put(b"absent", b"")
            else:
                self._put(b"points", np.ascontiguousarray(points, dtype="<f4").tobytes())

    def hexdigest(self) -> str:
        return self._hash.hexdigest()


def _text(value: object) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _points_by_frame(
    points: h5py.Dataset, offsets: npt.NDArray[np.int64], block_rows: int = 1 << 20
) -> Iterator[npt.NDArray[np.float32]]:
    """Yield each frame's rows of ``points``, reading the dataset in large blocks."""
    block_start, block = 0, np.zeros((0, 3), dtype=np.float32)
    for start, stop in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True):
        if stop > block_start + len(block):
            block_start = start
            block = np.asarray(points[start : max(stop, start + block_rows)])
        yield block[start - block_start : stop - block_start]


def fingerprint_of_file(file: h5py.File, cameras: Sequence[str], views: Sequence[str], sessions: Sequence[str]) -> str:
    """Recompute the fingerprint from the stored content (the file must be structurally valid)."""
    hasher = FingerprintHasher()
    for session in sessions:
        base = file[f"sessions/{session}"]
        uids = base["frame_uid"].asstr()[()]
        image_sets = [(camera, base[f"images/{camera}"]) for camera in cameras]
        encodings = [_text(dataset.attrs["encoding"]) for _, dataset in image_sets]
        clouds = []
        for view in views:
            group = base[f"clouds/{view}"]
            offsets = np.asarray(group["offsets"][()], dtype=np.int64)
            clouds.append((view, np.asarray(group["present"][()]), _points_by_frame(group["points"], offsets)))
        for local, uid in enumerate(uids):
            images: list[tuple[str, StoredImage]] = []
            for (camera, dataset), encoding in zip(image_sets, encodings, strict=True):
                payload = dataset[local]
                images.append((camera, (encoding, np.asarray(payload) if encoding == "raw" else bytes(payload))))
            frame_clouds = []
            for view, present, frames in clouds:
                points = next(frames)
                frame_clouds.append((view, points if present[local] else None))
            hasher.add_frame(str(uid), images, frame_clouds)
    return hasher.hexdigest()
