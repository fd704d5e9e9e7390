"""What ``score`` reads, in bulk, and the jobs it hands to the worker threads; the scoring fingerprint.

Frames are read per session slice: one contiguous range of a session's frames per read of each view's
clouds (``SoftPropDataset.view_clouds`` where the reader has it, else frame by frame), of the truth
(``truth_block``) and of the submission (``SubmissionReader.clouds``); poses once per session
(``session_poses``). Everything read goes into the scoring fingerprint as it is read, so nothing is read
twice. The main thread does nothing per frame but slice those arrays into :class:`ScoreJob` records.

Scoring fingerprint (``results.json`` ``scoring_fingerprint``), framed like the content fingerprint::

    H = sha256(b"softprop-scoring-fingerprint/1\\n"); put(tag, payload) as in format.fingerprint
    put(b"body_size", float64 size_mm); put(b"faces", int64 rest faces) where there is truth
    for each view in order: put(b"view", name); put(b"extrinsics", 16 float64); put(b"intrinsics", 9 float64);
        put(b"resolution", "W,H")
    for each scored frame in scoring order: put(b"uid", uid)
        put(b"pose", 16 float64 T_world_body) | put(b"no_pose", b"") | put(b"invalid_pose", b"")
        for each view: put(b"view", name); put(b"points", float32 xyz) | put(b"absent", b"");
            put(b"pixel_class", uint8 H x W) | put(b"visibility", uint8 H x W) | put(b"no_mask", b"")
        put(b"truth", float32 vertices) | put(b"no_truth", b"")
"""

from __future__ import annotations

import bisect
import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset
from softprop_data.metrics import Surface, ViewGeometry, frame_seed
from softprop_data.records.dataset import ViewCloud
from softprop_data.scoring.errors import SubmissionError
from softprop_data.scoring.rows import ScoreJob
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionReader

__all__ = ["BLOCK", "ScoringHasher", "frame_jobs", "has_truth", "session_of", "session_poses"]

BLOCK = 256  # frames of one session read together
_PREFIX = b"softprop-scoring-fingerprint/1\n"


class ScoringHasher:
    """Accumulates what ``score`` read; ``hexdigest()`` is the scoring fingerprint (see the module doc).

    Pieces are gathered and hashed ``FLUSH_BYTES`` at a time: the same byte stream, so the same digest,
    in a few large ``update`` calls instead of two per piece (each releases and retakes the GIL).
    """

    FLUSH_BYTES = 1 << 22

    def __init__(self) -> None:
        self._hash = hashlib.sha256(_PREFIX)
        self._pending: list[bytes | memoryview] = []
        self._size = 0

    def put(self, tag: bytes, payload: bytes | memoryview = b"") -> None:
        self._pending.append(tag + b"\0" + len(payload).to_bytes(8, "little"))
        self._pending.append(payload)
        self._size += len(payload) + len(tag) + 9
        if self._size >= self.FLUSH_BYTES:
            self._flush()

    def array(self, tag: bytes, values: npt.ArrayLike, dtype: str) -> None:
        array = np.ascontiguousarray(values, dtype=dtype)
        self.put(tag, array.data.cast("B") if array.size else b"")

    def _flush(self) -> None:
        self._hash.update(b"".join(self._pending))
        self._pending, self._size = [], 0

    def hexdigest(self) -> str:
        self._flush()
        return self._hash.hexdigest()


def has_truth(dataset: SoftPropDataset) -> bool:
    """Whether the reader offers the noiseless truth (format 1.1) and the dataset carries it."""
    return dataset.has_truth and dataset.body.rest_faces is not None


def session_of(dataset: SoftPropDataset) -> Any:
    """``index -> (session id, local index)`` without reading the file per frame."""
    ids = list(dataset.sessions)
    starts = [dataset.session_range(session).start for session in ids]

    def locate(index: int) -> tuple[str, int]:
        position = bisect.bisect_right(starts, index) - 1
        return ids[position], index - starts[position]

    return locate


@dataclass(frozen=True)
class _Block:
    session: str
    start: int  # local index range [start, stop) of the session read at once
    stop: int
    frames: list[tuple[str, int]]  # (uid, local index) scored, in scoring order


def _blocks(dataset: SoftPropDataset, order: Sequence[str]) -> Iterator[_Block]:
    locate = session_of(dataset)
    current: list[tuple[str, int]] = []
    session = ""
    for uid in order:
        name, local = locate(dataset.index_of(uid))
        if current and (name != session or len(current) >= BLOCK or abs(local - current[-1][1]) > BLOCK):
            yield _block(session, current)
            current = []
        session = name
        current.append((uid, local))
    if current:
        yield _block(session, current)


def _block(session: str, frames: list[tuple[str, int]]) -> _Block:
    locals_ = [local for _, local in frames]
    return _Block(session, min(locals_), max(locals_) + 1, frames)


def _bulk_clouds(dataset: SoftPropDataset) -> bool:
    """Whether ``view_clouds`` gives what ``view_cloud`` gives: not where a subclass (hidden labels) overrides
    ``view_cloud`` alone."""
    kind = type(dataset)
    return kind.view_cloud is SoftPropDataset.view_cloud or kind.view_clouds is not SoftPropDataset.view_clouds


def _view_clouds(dataset: SoftPropDataset, view: str, block: _Block) -> list[ViewCloud | None]:
    if _bulk_clouds(dataset):
        return list(dataset.view_clouds(view, block.session, block.start, block.stop))
    first = dataset.session_range(block.session).start
    wanted = {local for _, local in block.frames}
    return [
        dataset.view_cloud(view, first + local) if local in wanted else None for local in range(block.start, block.stop)
    ]


Poses = tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]


def session_poses(dataset: SoftPropDataset, session: str) -> Poses | None:
    """A session's T_world_body (F, 4, 4) and valid (F,), read once; None where it records no pose."""
    found = dataset.session_poses(session)
    if found is None:
        return None
    return np.asarray(found[0], dtype=np.float64), np.asarray(found[1], dtype=np.bool_)


def _truth(dataset: SoftPropDataset, block: _Block) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]] | None:
    found = dataset.truth_block(block.session, block.start, block.stop)
    return None if found is None else (np.asarray(found[0]), np.asarray(found[1], bool))


def _runs(positions: Sequence[int]) -> Iterator[tuple[int, int]]:
    """Maximal ranges [start, stop) of consecutive increasing positions."""
    start = previous = positions[0]
    for position in positions[1:]:
        if position != previous + 1:
            yield start, previous + 1
            start = position
        previous = position
    yield start, previous + 1


def _predictions(submission: SubmissionReader, view: str, positions: Sequence[int]) -> list[npt.NDArray[np.float32]]:
    clouds: list[npt.NDArray[np.float32]] = []
    for start, stop in _runs(positions):
        clouds.extend(submission.clouds(view, start, stop))
    return clouds


def _mask(cloud: ViewCloud) -> tuple[bytes, npt.NDArray[Any] | None]:
    classes = getattr(cloud, "pixel_class", None)
    if classes is not None:
        return b"pixel_class", classes
    if cloud.visibility is not None:
        return b"visibility", cloud.visibility
    return b"no_mask", None


def frame_jobs(
    dataset: SoftPropDataset,
    submission: SubmissionReader,
    order: Sequence[str],
    *,
    floor: bool = True,
    hasher: ScoringHasher | None = None,
) -> Iterator[ScoreJob]:
    """One job per scored (frame, view), frames in ``order``, views in dataset order, read in bulk."""
    hasher = hasher if hasher is not None else ScoringHasher()
    truth = floor and has_truth(dataset)
    faces = np.asarray(dataset.body.rest_faces) if truth else None
    hasher.array(b"body_size", [dataset.body.size_mm], "<f8")
    if faces is not None:
        hasher.array(b"faces", faces, "<i8")
    views = dataset.views
    view_body: dict[str, npt.NDArray[np.float64]] = {}
    intrinsics: dict[str, npt.NDArray[np.float64]] = {}
    for name, view in views.items():
        hasher.put(b"view", name.encode("utf-8"))
        hasher.array(b"extrinsics", view.extrinsics, "<f8")
        hasher.array(b"intrinsics", view.intrinsics, "<f8")
        hasher.put(b"resolution", f"{view.resolution[0]},{view.resolution[1]}".encode("ascii"))
        view_body[name] = np.linalg.inv(np.asarray(view.extrinsics, np.float64))
        intrinsics[name] = np.asarray(view.intrinsics, dtype=np.float64)
    position = {uid: index for index, uid in enumerate(submission.frame_uids)}
    poses: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]] | None] = {}
    for block in _blocks(dataset, order):
        if block.session not in poses:
            poses[block.session] = session_poses(dataset, block.session)
        pose = poses[block.session]
        clouds = {name: _view_clouds(dataset, name, block) for name in views}
        spots = [position[uid] for uid, _ in block.frames]
        sources = {name: name if name in submission.views else ALL_VIEWS for name in views}
        predicted = {source: _predictions(submission, source, spots) for source in set(sources.values())}
        surfaces = _truth(dataset, block) if truth else None
        for slot, (uid, local) in enumerate(block.frames):
            hasher.put(b"uid", uid.encode("utf-8"))
            world_body: npt.NDArray[np.float64] | None = np.eye(4)
            if pose is None:
                hasher.put(b"no_pose")
            elif pose[1][local]:
                world_body = pose[0][local]
                hasher.array(b"pose", world_body, "<f8")
            else:
                world_body = None
                hasher.put(b"invalid_pose")
            vertices = None
            if surfaces is not None and surfaces[1][local - block.start]:
                vertices = surfaces[0][local - block.start]
            for name, view in views.items():
                cloud = clouds[name][local - block.start]
                hasher.put(b"view", name.encode("utf-8"))
                if cloud is None:
                    hasher.put(b"absent")
                    continue
                hasher.array(b"points", cloud.points, "<f4")
                tag, mask = _mask(cloud)
                hasher.put(tag) if mask is None else hasher.array(tag, mask, "u1")
                source = sources[name]
                if source == ALL_VIEWS and mask is None:
                    raise SubmissionError(
                        f"{submission.path}: /views/all is a whole-body prediction, but {dataset.path} has no mask "
                        f"for view {name!r} in frame {uid}: nothing makes it comparable with that partial view; "
                        "submit one prediction per view"
                    )
                prediction = predicted[source][slot]
                geometry = None
                if world_body is not None:
                    geometry = ViewGeometry(view_body[name] @ world_body, intrinsics[name], view.resolution, mask)
                surface = None
                if vertices is not None and faces is not None:
                    surface = Surface(vertices, faces, len(prediction), frame_seed(uid))
                yield ScoreJob(uid, block.session, name, prediction, cloud.points, geometry, surface)
            hasher.array(b"truth", vertices, "<f4") if vertices is not None else hasher.put(b"no_truth")
