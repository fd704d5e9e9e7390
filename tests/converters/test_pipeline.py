"""convert(): the simulator's exports come back as the same dataset from every recording format."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from builders import rgbd_scene_mapping
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.converters import ConvertOptions, ExportInspection, convert, inspect_path
from softprop_data.errors import ConversionError, OutputExistsError
from softprop_data.format import open_dataset, validate
from softprop_data.simulate import SimulationConfig, simulate

FORMATS = ["raw", "rosbag1", "rosbag2", "mcap", "lcm"]
CONFIG = SimulationConfig("balloon", frames=10, sessions=2, seed=3, views=2, image_size=(16, 16), depth_size=(40, 30))


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("exports")
    return {fmt: simulate(CONFIG, root / fmt, fmt) for fmt in FORMATS}  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def converted(exports: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("converted")
    return {fmt: convert([folder], root / f"{fmt}.h5").path for fmt, folder in exports.items()}


def summary(path: Path) -> dict[str, object]:
    with open_dataset(path) as dataset:
        return {
            "uids": dataset.frame_uids(),
            "times": [dataset.frame_ref(i).time_ns for i in range(len(dataset))],
            "present": [[dataset.cloud(view, i) is not None for view in dataset.views] for i in range(len(dataset))],
            "counts": [
                [len(c) if (c := dataset.cloud(view, i)) is not None else 0 for view in dataset.views]
                for i in range(len(dataset))
            ],
        }


def test_every_export_format_converts_to_a_valid_dataset(converted: dict[str, Path]) -> None:
    for path in converted.values():
        assert validate(path) == []


@pytest.mark.parametrize("fmt", FORMATS[1:])
def test_every_format_gives_the_same_frames_clouds_and_images_as_raw(converted: dict[str, Path], fmt: str) -> None:
    assert summary(converted[fmt]) == summary(converted["raw"])
    with open_dataset(converted[fmt]) as dataset, open_dataset(converted["raw"]) as reference:
        for index in range(len(dataset)):
            assert dataset.images(index)["cam0"].tobytes() == reference.images(index)["cam0"].tobytes()
            for view in dataset.views:
                a, b = dataset.cloud(view, index), reference.cloud(view, index)
                if a is not None and b is not None:
                    np.testing.assert_allclose(a, b, atol=1e-3)


def test_frames_are_the_internal_camera_frames_that_arrived(
    converted: dict[str, Path], exports: dict[str, Path]
) -> None:
    with h5py.File(exports["raw"] / "truth.h5") as truth, open_dataset(converted["raw"]) as dataset:
        stamps = truth["s01/cam0/stamp_ns"][()]
        assert [dataset.frame_ref(i).time_ns for i in dataset.session_range("s01")] == sorted(stamps.tolist())


def test_each_frame_has_at_most_one_view_of_the_alternating_kinects(converted: dict[str, Path]) -> None:
    present = np.asarray(summary(converted["raw"])["present"])
    assert present.sum(axis=1).max() <= 1
    assert present[:, 0].any() and present[:, 1].any()


def test_the_sync_report_is_stored_with_each_session(converted: dict[str, Path]) -> None:
    with open_dataset(converted["lcm"]) as dataset:
        report = dataset.sessions["s01"].metadata["sync"]
        assert report["frames"] == dataset.session_frame_count("s01")
    assert {stream["stream"] for stream in report["streams"]} >= {"CAM0_IMAGE"}


def test_convert_prints_the_sync_report_and_refuses_an_existing_output(
    exports: dict[str, Path], tmp_path: Path
) -> None:
    output = tmp_path / "out.h5"
    first = CliRunner().invoke(main, ["convert", str(exports["raw"]), "-o", str(output)])
    assert first.exit_code == 0, first.output
    assert "sync on" in first.output and "skew median" in first.output
    again = CliRunner().invoke(main, ["convert", str(exports["raw"]), "-o", str(output)])
    assert again.exit_code == 2
    assert f"error: {output} already exists; pass --overwrite to replace it" in again.output


def test_convert_refuses_an_existing_output_unless_it_may_overwrite(exports: dict[str, Path], tmp_path: Path) -> None:
    output = tmp_path / "out.h5"
    output.write_bytes(b"the previous dataset")
    with pytest.raises(OutputExistsError, match="already exists; pass --overwrite to replace it"):
        convert([exports["raw"]], output)
    assert output.read_bytes() == b"the previous dataset"
    assert validate(convert([exports["raw"]], output, overwrite=True).path) == []


def test_inspecting_an_export_folder_inspects_each_session_recording(exports: dict[str, Path]) -> None:
    found = inspect_path(exports["rosbag1"])
    assert isinstance(found, ExportInspection) and found.mapping == exports["rosbag1"] / "mapping.toml"
    assert [inspection.path.name for inspection in found.recordings] == ["s01.bag", "s02.bag"]
    assert all(inspection.kind == "rosbag1" for inspection in found.recordings)
    assert [entry["path"] for entry in found.to_json()] == [str(inspection.path) for inspection in found.recordings]


def test_inspect_lists_topics_and_prints_a_starter_mapping(exports: dict[str, Path]) -> None:
    recording = exports["rosbag1"] / "s01.bag"
    result = CliRunner().invoke(main, ["convert", "--inspect", str(recording)])
    assert result.exit_code == 0, result.output
    assert "/cam0/image\tsensor_msgs/msg/Image" in result.output
    assert "[cameras.cam0]" in result.output and "[views.kinect0]" in result.output


def test_options_override_the_mapping(exports: dict[str, Path], tmp_path: Path) -> None:
    options = ConvertOptions(session_id="morning", operator="zoe", deformation="free", body="ball", body_size_mm=300.0)
    result = convert(
        [exports["raw"] / "s02"], tmp_path / "one.h5", mapping_path=exports["raw"] / "mapping.toml", options=options
    )
    with open_dataset(result.path) as dataset:
        assert list(dataset.sessions) == ["morning"]
        info = dataset.sessions["morning"]
        assert (info.operator, info.deformation) == ("zoe", "free")
        assert (dataset.body.name, dataset.body.size_mm) == ("ball", 300.0)


def _copy_export(source: Path, target: Path) -> Path:
    import shutil

    shutil.copytree(source, target)
    return target


def test_a_topic_missing_from_the_recording_is_named(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    mapping = folder / "mapping.toml"
    mapping.write_text(mapping.read_text().replace('"cam0/image"', '"cam9/image"'))
    with pytest.raises(ConversionError, match=r"topic 'cam9/image' \(camera cam0 images\).*not in the recording"):
        convert([folder], tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_timestamps_going_backwards_are_refused_or_skipped(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    index = folder / "s01" / "streams" / "kinect0" / "depth" / "index.csv"
    rows = list(csv.reader(index.open()))
    rows[2], rows[3] = rows[3], rows[2]
    with index.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    with pytest.raises(ConversionError, match=r"kinect0/depth.*timestamps do not increase"):
        convert([folder], tmp_path / "x.h5")
    result = convert([folder], tmp_path / "y.h5", options=ConvertOptions(on_error="skip"))
    assert [bad.reason for bad in result.bad_messages] == ["timestamp does not increase"]


def test_no_frame_within_the_tolerance_names_the_stream(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    mapping = folder / "mapping.toml"
    text = mapping.read_text()
    extra = '\n[cameras.cam1]\nimage = "kinect0/color"\ncamera_info = "kinect0/camera_info"\nframe_id = "kinect0"\n'
    extra += (
        "T_body_camera = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]\n"
    )
    text = text.replace('cameras = ["cam0"]', 'cameras = ["cam0", "cam1"]') + extra
    mapping.write_text(text)
    with pytest.raises(ConversionError, match=r"no frame matched within 0.001 ms.*'kinect0/color' matched 0"):
        convert([folder], tmp_path / "x.h5", options=ConvertOptions(tolerance_ms=0.001))


def test_the_json_result_lists_sessions_and_the_fingerprint(exports: dict[str, Path], tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["convert", str(exports["mcap"]), "-o", str(tmp_path / "m.h5"), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert set(report["sessions"]) == {"s01", "s02"} and len(report["fingerprint"]) == 64


JPEG_MIN_PSNR_DB = 26.0
"""JPEG (quality 95) keeps the simulator's default 64x64 images above this PSNR; sensor noise is what it loses."""


def test_jpeg_storage_keeps_images_within_a_stated_tolerance(tmp_path: Path) -> None:
    config = SimulationConfig("balloon", frames=4, sessions=1, seed=3, image_size=(64, 64), depth_size=(40, 30))
    export = simulate(config, tmp_path / "raw", "raw")
    raw = convert([export], tmp_path / "raw.h5").path
    jpeg = convert([export], tmp_path / "jpeg.h5", options=ConvertOptions(image_encoding="jpeg")).path
    with open_dataset(jpeg) as stored, open_dataset(raw) as exact:
        assert stored.stored_images(0)[0][1][0] == "jpeg"
        for index in range(len(exact)):
            error = stored.images(index)["cam0"].astype(float) - exact.images(index)["cam0"].astype(float)
            assert 10 * np.log10(255.0**2 / np.mean(error**2)) > JPEG_MIN_PSNR_DB


SHARED = Path(__file__).resolve().parents[3] / "shared" / "external"


def _legacy_folder(root: Path, frames: int = 12) -> Path:
    from softprop_data._open3d import open3d

    o3d = open3d()
    (root / "in").mkdir(parents=True)
    (root / "ex").mkdir()
    rng = np.random.default_rng(0)
    for index in range(frames):
        np.save(root / "in" / f"{index}.npy", np.full((8, 10, 15), index, np.uint8))
        cloud = o3d.geometry.PointCloud()
        cloud.points = o3d.utility.Vector3dVector(rng.normal(scale=0.1, size=(50, 3)) + np.array([0.0, 0.0, 0.8]))
        o3d.io.write_point_cloud(str(root / "ex" / f"{index}_downsample.pcd"), cloud)
        pose = np.eye(4)
        pose[:3, 3] = (0.0, 0.0, 0.8)
        np.save(root / "ex" / f"pose_{index}.npy", pose)
    return root


def test_a_legacy_deepsoro_folder_converts_in_numeric_order_and_millimetres(tmp_path: Path) -> None:
    folder = _legacy_folder(tmp_path / "baymax")
    result = convert([folder], tmp_path / "legacy.h5")
    assert validate(result.path) == []
    with open_dataset(result.path) as dataset:
        assert len(dataset) == 12 and list(dataset.cameras) == [f"cam{i}" for i in range(5)]
        assert [int(dataset.images(i)["cam0"][0, 0, 0]) for i in range(12)] == list(range(12))
        cloud = dataset.cloud("kinect0", 0)
        assert cloud is not None and np.abs(cloud).max() > 100  # mm: 0.1 m noise is ~100 mm, not 0.1
        assert np.abs(cloud.mean(axis=0)).max() < 60  # the tracked pose brings the cloud into the body frame
        assert dataset.attrs["source_kind"] == "deepsoro"


@pytest.mark.skipif(not (SHARED / "open3d_rgbd").is_dir(), reason="../shared/external/open3d_rgbd is absent")
def test_the_primesense_rgbd_folder_converts_through_the_raw_path(tmp_path: Path) -> None:
    from softprop_data.capture.ply import write_ply
    from softprop_data.converters.raw import RawPattern

    mapping = tmp_path / "mapping.toml"
    mapping.write_text(rgbd_scene_mapping({"primesense": "open3d_rgbd"}))
    write_ply(tmp_path / "prototype.ply", np.zeros((4, 3), np.float32))
    options = ConvertOptions(raw_pattern=RawPattern.rgbd())
    result = convert([SHARED / "open3d_rgbd"], tmp_path / "primesense.h5", mapping_path=mapping, options=options)
    assert validate(result.path) == []
    with open_dataset(result.path) as dataset:
        assert len(dataset) == 5
        assert dataset.cameras["rgb"].resolution == (640, 480)
        assert dataset.cameras["rgb"].intrinsics[0, 0] == 525.0
        cloud = dataset.view_cloud("depth", 0)
        assert cloud is not None and cloud.colors is not None and len(cloud.points) > 100_000
        assert 300.0 < float(np.median(cloud.points[:, 2])) < 5000.0  # a room, in mm


@pytest.mark.skipif(not (SHARED / "lcm").is_dir(), reason="../shared/external/lcm is absent")
def test_inspect_decodes_a_foreign_lcm_log_with_its_type_file() -> None:
    result = CliRunner().invoke(
        main,
        [
            "convert",
            "--inspect",
            str(SHARED / "lcm" / "example.lcmlog"),
            "--lcm-types",
            str(SHARED / "lcm" / "types"),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    topics = json.loads(result.output)["topics"]
    assert [(t["topic"], t["type"], t["count"]) for t in topics] == [("JOINT_TEST", "pronto.joint_state_t", 10)]


def test_a_toy_export_gets_its_body_frame_from_the_tags_within_2_mm_and_half_a_degree(tmp_path: Path) -> None:
    from softprop_data.simulate import Simulation

    config = SimulationConfig("toy", frames=12, sessions=1, seed=4, image_size=(16, 16))
    export = simulate(config, tmp_path / "toy", "raw")
    result = convert([export], tmp_path / "toy.h5")
    simulation = Simulation(config)
    start = simulation.session_start_ns(0)
    with h5py.File(export / "truth.h5") as truth, open_dataset(result.path) as dataset:
        offset = truth["s01/kinect0"].attrs["offset_ns"]  # the mapping's sync.offsets_ms undoes it
        stamps, true_ns = truth["s01/kinect0/stamp_ns"][()] - offset, truth["s01/kinect0/true_ns"][()]
        assert len(dataset) >= 10
        for index in range(len(dataset)):
            pose = dataset.pose(index)
            assert pose is not None and pose.valid and pose.source == "tag"
            assert set(pose.tags_seen) == {0, 1, 2, 3} and pose.reprojection_error_px < 1.0
            kinect = int(np.argmin(np.abs(stamps - dataset.frame_ref(index).time_ns)))
            expected = simulation.state(0, (true_ns[kinect] - start) / 1e9)[1]
            rotation = expected[:3, :3].T @ pose.matrix[:3, :3]
            angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))
            assert np.linalg.norm(pose.matrix[:3, 3] - expected[:3, 3]) < 2.0 and angle < 0.5


def test_frames_without_a_tag_are_dropped_or_marked_as_the_mapping_says(tmp_path: Path) -> None:
    config = SimulationConfig("toy", frames=6, sessions=1, seed=4, image_size=(16, 16))
    export = simulate(config, tmp_path / "toy", "raw")
    mapping = export / "mapping.toml"
    mapping.write_text(
        mapping.read_text()
        .replace("id = 0", "id = 40")
        .replace("id = 1", "id = 41")
        .replace("id = 2", "id = 42")
        .replace("id = 3", "id = 43")
    )
    with pytest.raises(ConversionError, match="no tag of the mapping's layout was seen"):
        convert([export], tmp_path / "dropped.h5")
    mapping.write_text(mapping.read_text().replace('on_missing = "drop"', 'on_missing = "mark"'))
    result = convert([export], tmp_path / "marked.h5")
    with open_dataset(result.path) as dataset:
        poses = [dataset.pose(index) for index in range(len(dataset))]
        assert poses and all(pose is not None and not pose.valid for pose in poses)
        assert all(dataset.cloud("kinect0", index) is None for index in range(len(dataset)))


def test_the_normalization_is_fitted_to_every_cloud_unless_the_mapping_is_asked_for(
    exports: dict[str, Path], converted: dict[str, Path], tmp_path: Path
) -> None:
    with open_dataset(converted["raw"]) as dataset:
        normalization = dataset.normalization
        normalized = [
            normalization.to_normalized(cloud)
            for view in dataset.views
            for index in range(len(dataset))
            if (cloud := dataset.cloud(view, index)) is not None
        ]
    extent = np.abs(np.concatenate(normalized)).max()
    assert 0.9 < extent <= 1.0
    kept = convert([exports["raw"]], tmp_path / "kept.h5", options=ConvertOptions(normalization="mapping"))
    with open_dataset(kept.path) as dataset:
        assert dataset.normalization.scale == pytest.approx(156.25)  # the simulator's, from the mapping


def test_processing_keys_out_the_curtain_and_bounds_every_cloud(converted: dict[str, Path]) -> None:
    with open_dataset(converted["raw"]) as dataset:
        for index in range(len(dataset)):
            for view in dataset.views:
                cloud = dataset.view_cloud(view, index)
                if cloud is not None:
                    assert len(cloud.points) <= 4096
                    assert cloud.visibility is not None and cloud.visibility.sum() >= len(cloud.points)
                    assert np.linalg.norm(cloud.points, axis=1).max() < 250.0  # the balloon, not the curtain


def test_converted_rgbd_views_store_pixel_classes_with_the_hands_as_occluders(converted: dict[str, Path]) -> None:
    from softprop_data.records.dataset import PixelClass

    with h5py.File(converted["raw"]) as file:
        assert file.attrs["schema_version"] == "1.1.0"
    occluders = 0
    with open_dataset(converted["raw"]) as dataset:
        for index in range(len(dataset)):
            for view in dataset.views:
                cloud = dataset.view_cloud(view, index)
                if cloud is None:
                    continue
                assert cloud.pixel_class is not None and cloud.pixel_class.shape == (30, 40)
                assert set(np.unique(cloud.pixel_class)) <= {
                    PixelClass.BACKGROUND,
                    PixelClass.BODY,
                    PixelClass.OCCLUDER,
                }
                assert (cloud.pixel_class == PixelClass.BODY).sum() >= len(cloud.points)
                occluders += int((cloud.pixel_class == PixelClass.OCCLUDER).sum())
    assert occluders > 0, "the balloon's hands are never occluders"


def test_a_depth_view_without_intrinsics_is_named(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    for session in ("s01", "s02"):
        index = folder / session / "streams" / "kinect1" / "camera_info" / "index.csv"
        index.write_text(index.read_text().splitlines()[0] + "\n")
    with pytest.raises(
        ConversionError,
        match=r"intrinsics missing for depth view kinect1: no camera info message on 'kinect1/camera_info'",
    ):
        convert([folder], tmp_path / "x.h5")


def test_a_depth_image_of_another_size_than_its_intrinsics_is_named(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    for session in ("s01", "s02"):
        info = folder / session / "streams" / "kinect0" / "camera_info" / "000000.json"
        calibration = json.loads(info.read_text())
        calibration["width"] = 64
        info.write_text(json.dumps(calibration))
    with pytest.raises(ConversionError, match=r"view kinect0, frame .*(differs|but its intrinsics are for)"):
        convert([folder], tmp_path / "x.h5")


def test_a_crop_that_removes_every_point_is_named(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = _copy_export(exports["raw"], tmp_path / "raw")
    mapping = folder / "mapping.toml"
    mapping.write_text(
        mapping.read_text().replace("[views.kinect0.processing]", "[views.kinect0.processing]\nrange_mm = [1.0, 2.0]")
    )
    with pytest.raises(ConversionError, match=r"view kinect0, frame at .* ns: the crop removes every point"):
        convert([folder], tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_a_recording_whose_name_is_not_a_session_id_gets_a_safe_one(exports: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    folder = tmp_path / "takes"
    folder.mkdir()
    shutil.copy(exports["rosbag1"] / "s01.bag", folder / "my run #1.bag")
    shutil.copy(exports["rosbag1"] / "mapping.toml", folder / "mapping.toml")
    shutil.copy(exports["rosbag1"] / "body_prototype.ply", folder / "body_prototype.ply")
    shutil.copy(exports["rosbag1"] / "body_rest.ply", folder / "body_rest.ply")
    result = convert([folder / "my run #1.bag"], tmp_path / "one.h5")
    assert list(result.reports) == ["my_run__1"]
