"""The PyTorch data loading: what a training loop gets from a softprop file and a split."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch
from builders import CAMERA_SIZE, header, intrinsics, make_frames, rigid, write_dataset

from softprop_data.errors import SoftPropError
from softprop_data.format import DatasetWriter, Frame, InternalCamera, SessionInfo, open_dataset
from softprop_data.models.data import FrameDataset, collate_frames, denormalize, make_loader
from softprop_data.splits import make_split, write_manifest


def write_rig(path: Path, *, cameras: int, views: int, frames: int = 4) -> Path:
    """A one-session dataset with ``cameras`` internal cameras of different sizes and the first ``views`` views."""
    given = header()
    given["cameras"] = [
        InternalCamera(f"cam{k}", intrinsics(8 + 2 * k, 6 + k), (8 + 2 * k, 6 + k), rigid(0.1 * k), np.zeros(5))
        for k in range(cameras)
    ]
    given["views"] = given["views"][:views]
    rng = np.random.default_rng(7)
    records = []
    for frame in make_frames(0, frames, with_pose=False):
        images = {
            camera.name: rng.integers(0, 256, (camera.resolution[1], camera.resolution[0], 3), dtype=np.uint8)
            for camera in given["cameras"]
        }
        clouds = {name: cloud for name, cloud in frame.clouds.items() if name in {v.name for v in given["views"]}}
        records.append(Frame(time_ns=frame.time_ns, images=images, clouds=clouds))
    with DatasetWriter(path, **given) as writer:
        writer.write_session(SessionInfo("s01", "free"), records)
    return path


def all_uids(path: Path) -> list[str]:
    with open_dataset(path) as dataset:
        return dataset.frame_uids()


def normalised(points: np.ndarray, path: Path) -> np.ndarray:
    with open_dataset(path) as dataset:
        center, scale = dataset.normalization.center, dataset.normalization.scale
    return ((points.astype(np.float64) - center) / scale).astype(np.float32)


@pytest.mark.parametrize("cameras", [1, 5])
@pytest.mark.parametrize("views", [1, 2])
def test_items_stack_cameras_as_channels_and_hold_one_cloud_per_view(tmp_path: Path, cameras: int, views: int) -> None:
    path = write_rig(tmp_path / "rig.h5", cameras=cameras, views=views)
    dataset = FrameDataset(path, all_uids(path), image_size=(10, 7), points_per_view=16)
    item = dataset[1]
    assert (dataset.channels, len(dataset.cameras), len(dataset.views)) == (3 * cameras, cameras, views)
    assert item["images"].shape == (3 * cameras, 7, 10) and item["images"].dtype == torch.float32
    assert item["clouds"].shape == (views, 16, 3) and item["clouds"].dtype == torch.float32
    assert item["lengths"].tolist() == [16] * views and item["lengths"].dtype == torch.int64
    assert item["present"].tolist() == [True] * views
    assert (item["frame_uid"], item["index"]) == (dataset.frame_uids[1], 1)
    dataset.close()


@pytest.mark.parametrize(("size", "interpolation"), [(4, cv2.INTER_AREA), ((16, 12), cv2.INTER_LINEAR)])
def test_images_are_the_stored_images_resized_in_camera_order(
    dataset_path: Path, size: int | tuple[int, int], interpolation: int
) -> None:
    width, height = (size, size) if isinstance(size, int) else size
    with FrameDataset(dataset_path, all_uids(dataset_path), image_size=size) as dataset:
        images = dataset[3]["images"].numpy()
    with open_dataset(dataset_path) as stored:
        expected = [
            cv2.resize(image, (width, height), interpolation=interpolation).transpose(2, 0, 1)
            for image in stored.images(3).values()
        ]
    np.testing.assert_array_equal(images, np.concatenate(expected).astype(np.float32) / 255.0)
    assert images.min() >= 0.0 and images.max() <= 1.0


def test_images_at_their_stored_size_are_not_resampled(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), image_size=CAMERA_SIZE) as dataset:
        images = dataset[0]["images"].numpy()
    with open_dataset(dataset_path) as stored:
        expected = np.concatenate([image.transpose(2, 0, 1) for image in stored.images(0).values()])
    np.testing.assert_array_equal(images * 255.0, expected.astype(np.float32))


def test_clouds_with_every_point_are_the_stored_clouds_normalised_and_zero_padded(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), points_per_view=None) as dataset:
        item = dataset[3]
        views = dataset.views
    with open_dataset(dataset_path) as stored:
        clouds = [stored.cloud(view, 3) for view in views]
    assert item["lengths"].tolist() == [len(cloud) for cloud in clouds if cloud is not None]
    assert item["clouds"].shape[1] == max(item["lengths"].tolist())
    for row, cloud in enumerate(clouds):
        assert cloud is not None
        np.testing.assert_array_equal(item["clouds"][row, : len(cloud)].numpy(), normalised(cloud, dataset_path))
        assert not item["clouds"][row, len(cloud) :].any()


def test_clouds_stay_in_millimetres_without_normalisation_and_denormalize_inverts_it(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)
    with FrameDataset(dataset_path, uids, points_per_view=None, normalize=False) as raw:
        millimetres = raw[0]["clouds"][0, : raw[0]["lengths"][0]]
    with FrameDataset(dataset_path, uids, points_per_view=None) as dataset:
        unit = dataset[0]["clouds"][0, : dataset[0]["lengths"][0]]
        center, scale = dataset.center, dataset.scale
    with open_dataset(dataset_path) as stored:
        np.testing.assert_array_equal(millimetres.numpy(), stored.cloud("kinect0", 0))
    back = denormalize(unit, center, scale)
    assert isinstance(back, torch.Tensor)
    torch.testing.assert_close(back, millimetres, rtol=0, atol=1e-4)
    np.testing.assert_allclose(denormalize(unit.numpy(), center, scale), millimetres.numpy(), atol=1e-4)


def test_an_absent_view_is_flagged_with_zero_length_and_zero_points(dataset_path: Path) -> None:
    with open_dataset(dataset_path) as stored:
        assert stored.cloud("kinect1", 0) is None  # the builders' second Kinect skips even frames
    for points in (8, None):
        with FrameDataset(dataset_path, all_uids(dataset_path), points_per_view=points) as dataset:
            item = dataset[0]
        assert item["present"].tolist() == [True, False]
        assert item["lengths"][1] == 0 and item["lengths"][0] > 0
        assert not item["clouds"][1].any()


def test_sampling_draws_distinct_stored_points_or_every_point_plus_repeats(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)
    with open_dataset(dataset_path) as stored:
        stored_cloud = normalised(stored.cloud("kinect0", 1), dataset_path)  # 21 points
    for points in (10, 40):
        with FrameDataset(dataset_path, uids, points_per_view=points) as dataset:
            sampled = dataset[1]["clouds"][0].numpy()
        assert len(sampled) == points
        rows = {tuple(row) for row in sampled}
        stored_rows = {tuple(row) for row in stored_cloud}
        assert rows <= stored_rows
        assert len(rows) == 10 if points == 10 else rows == stored_rows


def test_sampling_is_fixed_by_seed_and_epoch(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)

    def points(seed: int, epoch: int = 0) -> torch.Tensor:
        with FrameDataset(dataset_path, uids, points_per_view=8, seed=seed) as dataset:
            dataset.set_epoch(epoch)
            return dataset[2]["clouds"]

    assert torch.equal(points(0), points(0))
    assert not torch.equal(points(0), points(1))
    assert not torch.equal(points(0), points(0, epoch=1))
    assert torch.equal(points(0, epoch=1), points(1, epoch=0))  # the draw is seed + epoch


def test_collate_pads_clouds_to_the_longest_view_of_the_batch(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), points_per_view=None) as dataset:
        items = [dataset[0], dataset[3]]
    batch = collate_frames(items)
    longest = max(int(item["lengths"].max()) for item in items)
    assert batch["clouds"].shape == (2, 2, longest, 3)
    assert batch["images"].shape == (2, *items[0]["images"].shape)
    assert batch["lengths"].tolist() == [item["lengths"].tolist() for item in items]
    assert batch["present"].dtype == torch.bool and batch["frame_uid"] == [items[0]["frame_uid"], items[1]["frame_uid"]]
    assert batch["index"].tolist() == [0, 3]
    for row, item in enumerate(items):
        width = item["clouds"].shape[1]
        assert torch.equal(batch["clouds"][row, :, :width], item["clouds"])
        assert not batch["clouds"][row, :, width:].any()


def batches(dataset: FrameDataset, workers: int, epoch: int) -> list[dict[str, object]]:
    dataset.set_epoch(epoch)
    return list(make_loader(dataset, batch_size=3, workers=workers))


def assert_same_batches(first: list[dict[str, object]], second: list[dict[str, object]]) -> None:
    assert len(first) == len(second)
    for one, other in zip(first, second, strict=True):
        assert one["frame_uid"] == other["frame_uid"]
        for key in ("images", "clouds", "lengths", "present", "index"):
            assert torch.equal(one[key], other[key]), key  # type: ignore[arg-type]


def test_two_workers_yield_the_batches_of_one_process_in_every_epoch(dataset_path: Path) -> None:
    dataset = FrameDataset(dataset_path, all_uids(dataset_path), image_size=4, points_per_view=8)
    in_process = [batches(dataset, 0, epoch) for epoch in (0, 1)]
    dataset.close()
    loader = make_loader(dataset, batch_size=3, workers=2)
    per_epoch = []
    for epoch in (0, 1):  # the same persistent workers serve both epochs
        dataset.set_epoch(epoch)
        per_epoch.append(list(loader))
    for expected, got in zip(in_process, per_epoch, strict=True):
        assert_same_batches(expected, got)
    assert not torch.equal(per_epoch[0][0]["clouds"], per_epoch[1][0]["clouds"])
    assert [len(batch["frame_uid"]) for batch in per_epoch[0]] == [3, 3, 1]


def test_shuffling_is_fixed_by_the_loader_seed(dataset_path: Path) -> None:
    dataset = FrameDataset(dataset_path, all_uids(dataset_path), image_size=4, points_per_view=4)

    def order(seed: int) -> list[str]:
        return [
            uid for batch in make_loader(dataset, batch_size=2, shuffle=True, seed=seed) for uid in batch["frame_uid"]
        ]

    assert order(3) == order(3)
    assert order(3) != order(4)
    assert sorted(order(3)) == sorted(dataset.frame_uids)
    assert len(list(make_loader(dataset, batch_size=2, drop_last=True))) == 3
    dataset.close()


def test_the_parent_holds_no_open_file_after_construction_or_close(dataset_path: Path) -> None:
    dataset = FrameDataset(dataset_path, all_uids(dataset_path))
    h5py.File(dataset_path, "r+").close()  # fails while any handle of this process is open
    dataset[0]
    with pytest.raises(OSError, match="already open"):
        h5py.File(dataset_path, "r+")
    copied = copy.deepcopy(dataset)  # what worker start-up does: the copy carries no handle
    assert torch.equal(copied[0]["clouds"], dataset[0]["clouds"])
    copied.close()
    dataset.close()
    h5py.File(dataset_path, "r+").close()
    make_loader(dataset, workers=2)
    h5py.File(dataset_path, "r+").close()


def test_from_split_loads_the_frames_of_one_part(dataset_path: Path, tmp_path: Path) -> None:
    manifest = make_split(dataset_path, "session", leakage=False)
    split = tmp_path / "split.json"
    write_manifest(manifest, split)
    with FrameDataset.from_split(dataset_path, split, "test", points_per_view=4) as dataset:
        assert dataset.frame_uids == list(manifest.part("test").frame_uids)
        assert dataset[0]["frame_uid"] == dataset.frame_uids[0] and dataset.fingerprint == manifest.dataset_fingerprint


def test_a_missing_part_or_a_split_of_other_data_is_refused_naming_the_files(
    dataset_path: Path, tmp_path: Path
) -> None:
    split = tmp_path / "split.json"
    write_manifest(make_split(dataset_path, "session", leakage=False), split)
    with pytest.raises(SoftPropError, match=rf"{re.escape(str(split))}: no part 'validation'.*train"):
        FrameDataset.from_split(dataset_path, split, "validation")
    other = tmp_path / "other.h5"
    write_dataset(other, frames_per_session=(3, 3))
    foreign = tmp_path / "foreign.json"
    write_manifest(make_split(other, "session", leakage=False), foreign)
    with pytest.raises(SoftPropError, match=rf"{re.escape(str(foreign))}.*{re.escape(str(dataset_path))}"):
        FrameDataset.from_split(dataset_path, foreign, "train")


def test_unknown_frame_uids_are_refused_naming_the_file(dataset_path: Path) -> None:
    with pytest.raises(SoftPropError, match=rf"{re.escape(str(dataset_path))}: no frame 's09/000000'"):
        FrameDataset(dataset_path, ["s09/000000"])


def test_an_images_only_dataset_reads_no_clouds_but_the_same_images(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)
    with FrameDataset(dataset_path, uids, clouds=False) as images_only, FrameDataset(dataset_path, uids) as full:
        item, reference = images_only[0], full[0]
    torch.testing.assert_close(item["images"], reference["images"])
    assert not item["present"].any() and int(item["lengths"].sum()) == 0 and bool(reference["present"].any())


# -- the cache of decoded frames ------------------------------------------------------------------


def every_item(dataset: FrameDataset, epochs: tuple[int, ...] = (0, 1)) -> list[dict[str, object]]:
    items = []
    for epoch in epochs:
        dataset.set_epoch(epoch)
        items += [dataset[i] for i in range(len(dataset))]
    return items


def assert_same_items(first: list[dict[str, object]], second: list[dict[str, object]]) -> None:
    assert len(first) == len(second)
    for one, other in zip(first, second, strict=True):
        assert (one["frame_uid"], one["index"]) == (other["frame_uid"], other["index"])
        for key in ("images", "clouds", "lengths", "present"):
            assert one[key].dtype == other[key].dtype and torch.equal(one[key], other[key]), key  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "options",
    [
        {"image_size": 4, "points_per_view": 8},
        {"image_size": CAMERA_SIZE, "points_per_view": 40},
        {"image_size": (16, 12), "points_per_view": None, "normalize": False},
        {"clouds": False},
    ],
    ids=["shrunk", "stored-size-repeats", "every-point-mm", "images-only"],
)
def test_cached_items_are_the_uncached_items_bit_for_bit(dataset_path: Path, options: dict[str, object]) -> None:
    uids = all_uids(dataset_path)
    with FrameDataset(dataset_path, uids, cache_bytes=0, **options) as uncached:  # type: ignore[arg-type]
        expected = every_item(uncached)
        assert uncached.cached_bytes == 0
    with FrameDataset(dataset_path, uids, **options) as cached:  # type: ignore[arg-type]
        first, again = every_item(cached), every_item(cached)  # the first pass fills the cache, the second reads it
        assert cached.cached_bytes > 0
    assert_same_items(first, expected)
    assert_same_items(again, expected)


def test_a_cached_frame_is_served_without_the_file(dataset_path: Path, tmp_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), image_size=4, points_per_view=8) as dataset:
        expected = every_item(dataset)
        dataset.close()
        dataset_path.rename(tmp_path / "moved.h5")  # nothing left to read: every item must come from the cache
        assert_same_items(every_item(dataset), expected)
        dataset.clear_cache()
        assert dataset.cached_bytes == 0
        with pytest.raises(SoftPropError):
            dataset[0]


def test_items_do_not_share_memory_with_the_cache(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), points_per_view=None, normalize=False) as dataset:
        expected = dataset[2]
        item = dataset[2]
        for key in ("images", "clouds"):
            item[key].add_(1.0)  # a training loop may write into its batch
        assert_same_items([dataset[2]], [expected])


def test_the_cache_holds_at_most_its_bytes_and_zero_turns_it_off(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)
    with FrameDataset(dataset_path, uids, image_size=4, points_per_view=8) as full:
        every_item(full, (0,))
        per_frame = full.cached_bytes / len(uids)
    with FrameDataset(dataset_path, uids, image_size=4, points_per_view=8, cache_bytes=int(2.5 * per_frame)) as part:
        reference = every_item(part)
        assert 0 < part.cached_bytes <= part.cache_bytes and len(part._cache) < len(uids)
    with FrameDataset(dataset_path, uids, image_size=4, points_per_view=8, cache_bytes=0) as none:
        assert_same_items(every_item(none), reference)
        assert none.cached_bytes == 0 and not none._cache
    with pytest.raises(SoftPropError, match="cache_bytes -1"):
        FrameDataset(dataset_path, uids, cache_bytes=-1)


def test_a_copy_for_a_worker_starts_with_an_empty_cache_and_yields_the_same_items(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), image_size=4, points_per_view=8) as dataset:
        expected = every_item(dataset)
        copied = copy.deepcopy(dataset)
        assert copied.cached_bytes == 0 and dataset.cached_bytes > 0
        assert_same_items(every_item(copied), expected)
        copied.close()


def test_workers_with_warm_caches_yield_the_batches_of_an_uncached_process(dataset_path: Path) -> None:
    uids = all_uids(dataset_path)
    with FrameDataset(dataset_path, uids, image_size=4, points_per_view=8, cache_bytes=0) as uncached:
        expected = [batches(uncached, 0, epoch) for epoch in (0, 1, 2)]
    dataset = FrameDataset(dataset_path, uids, image_size=4, points_per_view=8)
    loader = make_loader(dataset, batch_size=3, workers=2)
    for epoch, want in zip((0, 1, 2), expected, strict=True):  # epochs 1 and 2 come from the workers' caches
        dataset.set_epoch(epoch)
        assert_same_batches(want, list(loader))


def test_collating_items_of_one_width_is_the_padded_stack_bit_for_bit(dataset_path: Path) -> None:
    with FrameDataset(dataset_path, all_uids(dataset_path), image_size=4, points_per_view=8) as dataset:
        items = [dataset[i] for i in range(len(dataset))]
    batch = collate_frames(items)
    padded = torch.zeros((len(items), 2, 8, 3), dtype=torch.float32)
    for row, item in enumerate(items):  # the general path: zero-padded rows
        padded[row, :, : item["clouds"].shape[1]] = item["clouds"]
    assert batch["clouds"].dtype == torch.float32 and torch.equal(batch["clouds"], padded)
    assert torch.equal(batch["images"], torch.stack([item["images"] for item in items]))
