"""PyTorch data loading: a softprop file and a split part as a ``Dataset``, its collate function and loader.

Each process opens the HDF5 file itself, on its first item: construction reads the header and
closes the file, and a handle never crosses into DataLoader workers (h5py handles do not
survive fork, and an open handle blocks a later writer's lock). A caller that holds the file open
already (``train``) may lend its handle (``dataset=``): the header is read from it and the items of
this process read through it; ``close()`` then only lets go of it, and a worker opens its own.

Items hold the internal cameras stacked as channels (3 x cameras, in the dataset's camera order) at
a configured resolution, and one normalised cloud per external view with presence flags and
lengths. Point sampling is drawn from (seed + epoch, frame uid, view) alone, so workers and
repeated epochs agree.

Each process keeps what it has read in RAM (``cache_bytes``, 1 GiB by default; 0 turns it off):
a frame's images as uint8 planes already resized, and its stored clouds, so later epochs read
nothing from the file and decode nothing. Items are the same bit for bit with or without it:
sampling, normalisation and the conversion to float happen on every read. A frame costs
3 x cameras x width x height bytes of images plus 12 bytes a stored point per view: at 32x32,
toy-v2's 1,000 training frames (6 cameras, 4,096 points) hold 68 MB, toy-v1's 5,250 (5 cameras)
339 MB. Each DataLoader worker keeps its own cache of the frames it served.

With ``geometry`` (for ``--target body``), items also carry where each view saw the body:
``view_body`` (V, 4, 4) float64, T_view_body, and ``masks``, each view's stored pixel classes (or
1.0 visibility) or None where absent (``placement.py``; 77 KB a view at 320x240, cached too).
Construction then refuses frames without a valid pose and views without a mask.

With ``truth`` (for ``--supervision truth``), items also carry ``truth`` (P, 3) float32: ``points_per_view``
area samples of the frame's noiseless truth surface (the deformed rest mesh, body frame), normalised like
the clouds and drawn from (seed + epoch, frame uid) (``truth.py``); the truth's vertices are cached (12 bytes
a vertex). Construction then refuses frames without truth (``MissingTruthError``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numpy as np
import numpy.typing as npt
import torch
import torch.utils.data

from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.metrics.oracle import sample_surface
from softprop_data.models.errors import ModelError
from softprop_data.models.placement import ViewCamera, body_poses, check_masks, sessions_of, view_cameras
from softprop_data.models.truth import check_truth, truth_seed
from softprop_data.records.dataset import ViewCloud
from softprop_data.splits import SplitError, check_manifest, cited_fingerprint, read_manifest

__all__ = ["DEFAULT_CACHE_BYTES", "FrameDataError", "FrameDataset", "collate_frames", "denormalize", "make_loader"]

Points = TypeVar("Points", npt.NDArray[Any], torch.Tensor)

DEFAULT_CACHE_BYTES = 1 << 30
"""How much of what it reads a ``FrameDataset`` keeps in RAM per process, unless told otherwise."""


class FrameDataError(ModelError):
    """Frames cannot be loaded as asked (unknown frame uids, bad sizes)."""


def _image_size(value: int | tuple[int, int]) -> tuple[int, int]:
    width, height = (value, value) if isinstance(value, int) else value
    if int(width) < 1 or int(height) < 1:
        raise FrameDataError(f"image_size {value!r} must be positive: give (width, height) or one side")
    return int(width), int(height)


def _draw_seed(seed: int, uid: str, view: str) -> int:
    """A seed from the text of its inputs: Python's hash() is salted per process, sha256 is not."""
    digest = hashlib.sha256(f"softprop-points/{seed}/{uid}/{view}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def sample_rows(count: int, wanted: int, seed: int) -> npt.NDArray[np.int64]:
    """``wanted`` row indices of a ``count``-row cloud: without replacement when there are enough rows,
    else every row once plus draws with replacement for the rest (so no real point is lost)."""
    rng = np.random.default_rng(seed)
    if count >= wanted:
        return rng.choice(count, wanted, replace=False).astype(np.int64)
    extra = rng.integers(0, count, wanted - count)
    return rng.permutation(np.concatenate([np.arange(count), extra])).astype(np.int64)


class _Stored(NamedTuple):
    """One frame as read from the file: resized uint8 image planes and the stored clouds (None: absent)."""

    planes: npt.NDArray[np.uint8]
    clouds: tuple[npt.NDArray[np.float32] | None, ...]
    masks: tuple[npt.NDArray[Any] | None, ...] = ()  # with geometry: each view's pixel classes or visibility
    truth: npt.NDArray[np.float32] | None = None  # with truth: the truth surface's vertices (R, 3), mm


class FrameDataset(torch.utils.data.Dataset[dict[str, Any]]):
    """The frames ``frame_uids`` of the softprop file ``path``, as tensors (see ``__getitem__``)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        frame_uids: Sequence[str],
        *,
        image_size: int | tuple[int, int] = 64,
        points_per_view: int | None = 2048,
        seed: int = 0,
        normalize: bool = True,
        clouds: bool = True,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
        geometry: bool = False,
        truth: bool = False,
        dataset: SoftPropDataset | None = None,
    ) -> None:
        if points_per_view is not None and points_per_view < 1:
            raise FrameDataError(f"points_per_view {points_per_view} must be positive, or None for every point")
        if truth and points_per_view is None:
            raise FrameDataError("truth samples need a count: give points_per_view")
        if cache_bytes < 0:
            raise FrameDataError(f"cache_bytes {cache_bytes} must be 0 (no cache) or more")
        self.path = Path(path)
        self.frame_uids = [str(uid) for uid in frame_uids]
        self.image_size = _image_size(image_size)  # (width, height)
        self.points_per_view = points_per_view
        self.seed = int(seed)
        self.normalize = normalize
        self.read_clouds = clouds  # False for prediction: images only, every view reported absent
        self.geometry = geometry
        self.read_truth = truth
        with _header_source(self.path, dataset) as source:
            self._read_header(source)
        self.channels = 3 * len(self.cameras)
        # shared memory, so set_epoch in the parent reaches persistent workers too
        self._epoch = torch.zeros(1, dtype=torch.int64).share_memory_()
        self._dataset: SoftPropDataset | None = dataset  # None: opened on this process's first item
        self._owner_pid = os.getpid() if dataset is not None else 0
        self._borrowed = dataset is not None  # the caller's handle: let go of by close(), never closed here
        self.cache_bytes = int(cache_bytes)
        self._cache: dict[int, _Stored] = {}
        self._cached_bytes = 0

    def _read_header(self, dataset: SoftPropDataset) -> None:
        """The cameras, views, normalisation and frame indices (with ``geometry``, where each view saw the body;
        with ``truth``, the mesh's faces), checked: what every item needs, read once."""
        self.views = list(dataset.views)
        self.cameras = list(dataset.cameras)
        self.center = np.asarray(dataset.normalization.center, dtype=np.float64).reshape(3)
        self.scale = float(dataset.normalization.scale)
        self.fingerprint = cited_fingerprint(dataset)  # a public file cites its full dataset
        self._indices = self._global_indices(dataset)
        self.view_cameras: tuple[ViewCamera, ...] = view_cameras(dataset) if self.geometry else ()
        self._world_body = body_poses(dataset, self._indices, self.frame_uids) if self.geometry else None
        self._view_world = np.stack([camera.view_world for camera in self.view_cameras]) if self.geometry else None
        self._located = sessions_of(dataset, self._indices) if self.geometry else []
        if self.geometry:
            check_masks(dataset, self._indices, self.frame_uids)
        if self.read_truth:
            check_truth(dataset, self._indices, self.frame_uids)
        self._faces = np.asarray(dataset.body.rest_faces, dtype=np.int64) if self.read_truth else None

    def _global_indices(self, dataset: SoftPropDataset) -> list[int]:
        indices = []
        for uid in self.frame_uids:
            try:
                indices.append(dataset.index_of(uid))
            except KeyError:
                raise FrameDataError(
                    f"{self.path}: no frame {uid!r}; give uids of this file (a split made for it)"
                ) from None
        return indices

    @classmethod
    def from_split(
        cls,
        path: str | os.PathLike[str],
        split_path: str | os.PathLike[str],
        part: str = "train",
        *,
        dataset: SoftPropDataset | None = None,
        **options: Any,
    ) -> FrameDataset:
        """The frames of one part of a split manifest, after checking the manifest fits the file (read through
        ``dataset``, the file at ``path`` held open by the caller, where given)."""
        manifest = read_manifest(split_path)
        with _header_source(Path(path), dataset) as source:
            check_manifest(manifest, source, str(split_path))
        names = [existing.name for existing in manifest.parts]
        if part not in names:
            raise SplitError(f"{split_path}: no part {part!r} in this split of {path}; its parts are {names}")
        return cls(path, manifest.part(part).frame_uids, dataset=dataset, **options)

    # -- the handle, one per process --------------------------------------------------------

    def _reader(self) -> SoftPropDataset:
        if self._dataset is None or self._owner_pid != os.getpid():
            self._dataset = open_dataset(self.path)  # an inherited handle is dropped, never used
            self._owner_pid = os.getpid()
            self._borrowed = False
        return self._dataset

    def close(self) -> None:
        """Close this process's handle (or let go of a lent one); the next item opens the file again."""
        if self._dataset is not None and self._owner_pid == os.getpid() and not self._borrowed:
            self._dataset.close()
        self._dataset = None
        self._borrowed = False

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_dataset"], state["_borrowed"] = None, False
        state["_cache"], state["_cached_bytes"] = {}, 0  # a pickled copy fills its own cache
        return state

    @property
    def cached_bytes(self) -> int:
        """The bytes this process's cache holds now (at most ``cache_bytes``)."""
        return self._cached_bytes

    def clear_cache(self) -> None:
        """Forget every cached frame of this process."""
        self._cache, self._cached_bytes = {}, 0

    def __enter__(self) -> FrameDataset:
        return self

    def __exit__(self, *exception: object) -> None:
        self.close()

    # -- items ------------------------------------------------------------------------------

    def set_epoch(self, epoch: int) -> None:
        """Reseed the point sampling for ``epoch`` (seed + epoch); call before iterating the loader."""
        self._epoch.fill_(int(epoch))

    def __len__(self) -> int:
        return len(self.frame_uids)

    def __getitem__(self, i: int) -> dict[str, Any]:
        """One frame: ``images`` (channels, H, W) float32 in [0, 1]; ``clouds`` (V, P, 3) float32,
        normalised (or mm), zero where absent or padded; ``lengths`` (V,) int64; ``present`` (V,) bool;
        ``frame_uid``; ``index`` (position in ``frame_uids``); with ``geometry``, ``view_body`` and ``masks``;
        with ``truth``, ``truth`` (P, 3) float32, samples of the truth surface, normalised (or mm)."""
        if not 0 <= i < len(self):
            raise IndexError(f"{self.path}: item {i} out of range 0..{len(self) - 1}")
        uid = self.frame_uids[i]
        stored = self._stored(i)
        clouds = [self._cloud(points, uid, view) for points, view in zip(stored.clouds, self.views, strict=True)]
        width = self.points_per_view or max((len(cloud) for cloud in clouds), default=0)
        stacked = np.zeros((len(self.views), width, 3), dtype=np.float32)
        for row, cloud in enumerate(clouds):
            stacked[row, : len(cloud)] = cloud
        item = {
            "images": torch.from_numpy(stored.planes.astype(np.float32) / 255.0),
            "clouds": torch.from_numpy(stacked),
            "lengths": torch.tensor([len(cloud) for cloud in clouds], dtype=torch.int64),
            "present": torch.tensor([len(cloud) > 0 for cloud in clouds], dtype=torch.bool),
            "frame_uid": uid,
            "index": i,
        }
        if self._world_body is not None:
            item["view_body"] = torch.from_numpy(self._view_world @ self._world_body[i])
            item["masks"] = stored.masks
        if stored.truth is not None:
            item["truth"] = torch.from_numpy(self._truth_points(stored.truth, uid))
        return item

    def _stored(self, i: int) -> _Stored:
        """Frame ``i`` as read: from the cache, else from the file (and then cached, while it fits)."""
        cached = self._cache.get(i)
        if cached is not None:
            return cached
        dataset, index = self._reader(), self._indices[i]
        if self.geometry and self.read_clouds:
            stored = self._stored_with_masks(dataset, i)
        else:
            clouds = tuple(dataset.cloud(view, index) if self.read_clouds else None for view in self.views)
            stored = _Stored(self._planes(dataset, index), clouds)
        if self.read_truth:
            stored = stored._replace(truth=dataset.truth(index))
        arrays: list[npt.NDArray[Any]] = [stored.planes]
        arrays += [array for array in (*stored.clouds, *stored.masks, stored.truth) if array is not None]
        size = sum(array.nbytes for array in arrays)
        if self._cached_bytes + size <= self.cache_bytes:
            for array in arrays:
                array.flags.writeable = False  # shared by every later item of this frame
            self._cache[i] = stored
            self._cached_bytes += size
        return stored

    def _stored_with_masks(self, dataset: SoftPropDataset, i: int) -> _Stored:
        """Frame ``i`` with each view's mask: pixel classes where stored, else the 1.0 visibility."""
        session, local = self._located[i]
        clouds: list[npt.NDArray[np.float32] | None] = []
        masks: list[npt.NDArray[Any] | None] = []
        for view in self.views:
            cloud = dataset.view_clouds(view, session, local, local + 1)[0]
            clouds.append(None if cloud is None else np.asarray(cloud.points, dtype=np.float32))
            masks.append(None if cloud is None else _mask_of(cloud))
        return _Stored(self._planes(dataset, self._indices[i]), tuple(clouds), tuple(masks))

    def _planes(self, dataset: SoftPropDataset, index: int) -> npt.NDArray[np.uint8]:
        """The frame's images, resized, as (3 x cameras, H, W) uint8 planes in camera order."""
        import cv2

        width, height = self.image_size
        planes = []
        for image in dataset.images(index).values():
            if image.shape[:2] != (height, width):
                shrinking = width <= image.shape[1] and height <= image.shape[0]
                interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
                image = np.asarray(cv2.resize(image, (width, height), interpolation=interpolation), dtype=np.uint8)
            planes.append(np.transpose(image, (2, 0, 1)))
        return np.concatenate(planes)

    def _truth_points(self, vertices: npt.NDArray[np.float32], uid: str) -> npt.NDArray[np.float32]:
        """``points_per_view`` area samples of the truth surface, drawn from (seed + epoch, uid), normalised."""
        if self._faces is None or self.points_per_view is None:
            raise FrameDataError(f"{self.path}: this dataset was opened without truth; pass truth=True")
        seed = truth_seed(self.seed + int(self._epoch.item()), uid)
        points = sample_surface(vertices, self._faces, self.points_per_view, seed)
        if not self.normalize:
            return points.astype(np.float32)
        return ((points - self.center) / self.scale).astype(np.float32)

    def _cloud(self, points: npt.NDArray[np.float32] | None, uid: str, view: str) -> npt.NDArray[np.float32]:
        if points is None:
            return np.zeros((0, 3), dtype=np.float32)
        if self.points_per_view is not None:
            seed = _draw_seed(self.seed + int(self._epoch.item()), uid, view)
            points = points[sample_rows(len(points), self.points_per_view, seed)]
        if not self.normalize:
            return np.asarray(points, dtype=np.float32)
        return ((np.asarray(points, dtype=np.float64) - self.center) / self.scale).astype(np.float32)


def _header_source(path: Path, dataset: SoftPropDataset | None) -> contextlib.AbstractContextManager[SoftPropDataset]:
    """The lent ``dataset`` (left open), or the file at ``path`` opened for the header and closed after."""
    return contextlib.nullcontext(dataset) if dataset is not None else open_dataset(path)


def _mask_of(cloud: ViewCloud) -> npt.NDArray[Any] | None:
    """A view's pixel classes where stored, else its format 1.0 visibility mask."""
    return cloud.pixel_class if cloud.pixel_class is not None else cloud.visibility


def collate_frames(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack items into a batch; clouds are zero-padded to the batch's longest view (a no-op with
    ``points_per_view``). ``frame_uid`` becomes a list of str, ``index`` an int64 tensor."""
    widths = {item["clouds"].shape[1] for item in batch}
    if len(widths) == 1:  # every item sampled to points_per_view: nothing to pad, one stack (3 ms less a batch)
        clouds = torch.stack([item["clouds"] for item in batch]).to(torch.float32)
    else:
        clouds = torch.zeros((len(batch), batch[0]["clouds"].shape[0], max(widths), 3), dtype=torch.float32)
        for row, item in enumerate(batch):
            clouds[row, :, : item["clouds"].shape[1]] = item["clouds"]
    collated = {
        "images": torch.stack([item["images"] for item in batch]),
        "clouds": clouds,
        "lengths": torch.stack([item["lengths"] for item in batch]),
        "present": torch.stack([item["present"] for item in batch]),
        "frame_uid": [item["frame_uid"] for item in batch],
        "index": torch.tensor([item["index"] for item in batch], dtype=torch.int64),
    }
    if "view_body" in batch[0]:
        collated["view_body"] = torch.stack([item["view_body"] for item in batch])
        collated["masks"] = [item["masks"] for item in batch]
    if "truth" in batch[0]:
        collated["truth"] = torch.stack([item["truth"] for item in batch])
    return collated


def _worker_init(worker_id: int) -> None:
    """Open nothing: each worker's dataset copy opens the file on its first item."""
    info = torch.utils.data.get_worker_info()
    if info is not None and isinstance(info.dataset, FrameDataset):
        info.dataset._dataset = None  # a copy made by fork carries the parent's object, never its use


def make_loader(
    dataset: FrameDataset,
    *,
    batch_size: int = 16,
    shuffle: bool = False,
    workers: int = 0,
    seed: int = 0,
    drop_last: bool = False,
) -> torch.utils.data.DataLoader[dict[str, Any]]:
    """The recipe: seeded shuffling, ``workers`` persistent worker processes, pinned memory on CUDA."""
    if workers > 0:
        dataset.close()  # so no open handle is forked into the workers
    generator = torch.Generator()
    generator.manual_seed(seed)
    return torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=workers,
        collate_fn=collate_frames,
        generator=generator,
        worker_init_fn=_worker_init,
        persistent_workers=workers > 0,
        pin_memory=torch.cuda.is_available(),
        drop_last=drop_last,
    )


def denormalize(points: Points, center: npt.ArrayLike | torch.Tensor, scale: float) -> Points:
    """Normalised points back to millimetres: ``points * scale + center`` (the inverse of the items' clouds)."""
    if isinstance(points, torch.Tensor):
        offset = torch.as_tensor(center, dtype=points.dtype, device=points.device)
        return points * scale + offset
    array = np.asarray(points)
    millimetres: npt.NDArray[Any] = array * scale + np.asarray(center)
    return millimetres.astype(array.dtype) if np.issubdtype(array.dtype, np.floating) else millimetres
